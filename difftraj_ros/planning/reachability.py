"""Can the lander still reach a landing site? A 3-DoF point-mass test by lossless convexification.

The translational part of the problem from the current position, velocity and mass, with the
attitude dropped (Açıkmeşe & Ploen, JGCD 30(5) 2007): thrust acceleration ``u = T / m`` with a
slack ``Γ ≥ ‖u‖`` and ``z = ln m``, on ``N`` intervals of a fixed ``t_f`` with ``u`` held per
interval (exact double-integrator steps)::

    r_{k+1} = r_k + Δt v_k + ½ Δt² (u_k + g),   v_{k+1} = v_k + Δt (u_k + g),   z_{k+1} = z_k − α Δt Γ_k
    ‖u_k‖ ≤ Γ_k,   T_min e^{−z̄_k} (1 − (z_k − z̄_k)) ≤ Γ_k ≤ T_max e^{−z̄_k} (1 − (z_k − z̄_k)),
    z_k ≥ ln m_dry
    tan γ ‖r_k,xy − site‖ ≤ r_k,z (with a glideslope; else r_k,z ≥ 0),   r_N = (site, 0),   v_N = v_f
    cos θ_k ‖u_k‖ ≤ e_0 · u_k,   cos φ_k ‖u_k‖ ≤ u_k,z   (where θ_k, φ_k < 90°)

with ``z̄_k = ln(m_wet − α T_max t_k)`` (the mass bound's tangent point; the bounds are its first-order
expansions). The last line keeps what the attitude allows: the thrust is within the gimbal angle of
the body axis, which turns at most ω_max, so during interval k it is within
``θ_k = γ_gimbal + ω_max t_{k+1}`` of the initial body axis ``e_0`` and, as touchdown is upright and
at rest, within ``φ_k = γ_gimbal + ω_max (t_f − t_k)`` of vertical.

A site is *reachable* when this SOCP is feasible for one of the final times of a grid (``T_F_GRID``,
or ``DIVERT_MULTIPLES`` of a known optimum's t_f: :func:`grid_near`), tried in order (Clarabel's own
API; per final time the SOCP is assembled once, a site changes only its right-hand side). The 6-DoF
vehicle's attitude dynamics are only bounded here: with the full ``T_max`` (``THRUST_MARGIN``) the
test is a relaxation of the 6-DoF problem up to the grid of final times, so a rejected site cannot be
landed on and the planner spends no refinement on it, while 13.5 % of random sites pass that SCvx
cannot land on.
"""

import math

import clarabel
import numpy as np
import scipy.sparse as sp

NODES = 15
T_F_GRID = (2.0, 3.0, 4.0, 5.5, 7.5)   # final times tried, non-dimensional (Table 2 optima: ~1.8-6)
# With a known nearby optimum (the divert's t_f*): final times as multiples of it. A site near the free-site
# optimum needs a little more time than t_f*; the point-mass needs no more than the 6-DoF vehicle.
DIVERT_MULTIPLES = (1.1, 1.5, 2.2)
# The upper thrust bound the point mass may use, as a fraction of T_max. `bench reachability --n 200`
# (seed 0) against 6-DoF reference solves: agreement 86.5 % at 1.0 (27 sites called reachable that the
# 6-DoF solver cannot land on, none the other way), 92.5 % at 0.8 (11 and 4; on 100 held-out pairs,
# seed 1: 97 %, 1 and 2), 93 % at 0.75 (6 and 8). Below 1 the test is no longer a relaxation and
# rejects sites SCvx can land on (side by side on 24 requests: one plan the baseline made was lost), so
# the planner keeps 1.0: a wrong "reachable" costs one refinement, a wrong "unreachable" a plan.
THRUST_MARGIN = 1.0
_DIM = 7        # r (3), v (3), z per node
_CONTROL = 4    # u (3), Γ per interval


def grid_near(t_f):
    """Final times to try for sites near a landing whose optimal time is ``t_f`` (None: ``T_F_GRID``)."""
    return T_F_GRID if t_f is None else tuple(m * float(t_f) for m in DIVERT_MULTIPLES)


class _Rows:
    """Constraint rows ``A x + s = b`` collected block by block: ``cols``, ``coefs`` ``(R, E)``, ``rhs (R,)``."""

    def __init__(self):
        self.rows, self.cols, self.vals, self.b, self.count = [], [], [], [], 0

    def add(self, cols, coefs, rhs):
        cols = np.atleast_2d(cols)
        coefs = np.broadcast_to(coefs, cols.shape)
        self.rows.append(np.repeat(self.count + np.arange(cols.shape[0]), cols.shape[1]))
        self.cols.append(cols.ravel())
        self.vals.append(np.asarray(coefs, dtype=float).ravel())
        self.b.append(np.broadcast_to(np.asarray(rhs, dtype=float), (cols.shape[0],)))
        self.count += cols.shape[0]
        return self.count - cols.shape[0]   # the first row of the block

    def matrix(self, n_var):
        return (sp.csc_matrix((np.concatenate(self.vals), (np.concatenate(self.rows), np.concatenate(self.cols))),
                              shape=(self.count, n_var)), np.concatenate(self.b).astype(float))


class Reachability:
    """The 3-DoF reachability test from one start (a :class:`~difftraj_ros.vehicle.problem.Problem`'s
    ``r0``, ``v0``, ``m_wet``, thrust bounds, ``alpha_m``, ``g``, ``v_f`` and glideslope). The SOCP of each
    final time is assembled once; a site only changes its right-hand side."""

    def __init__(self, problem, nodes=NODES, t_f_grid=T_F_GRID, thrust_margin=THRUST_MARGIN):
        self.problem, self.N, self.t_f_grid = problem, int(nodes), tuple(t_f_grid)
        self.T_max = thrust_margin * problem.T_max
        self.settings = clarabel.DefaultSettings()
        self.settings.verbose = False
        self.settings.max_iter = 50
        self._socps = {}

    def _socp(self, t_f):
        """``(P, q, A, b, cones, site_rows)`` for ``t_f``: ``site_rows`` ``(rows (R,), coefs (R, 2))`` says
        which entries of ``b`` are ``coefs · site``."""
        p, N = self.problem, self.N
        dt, g, alpha = t_f / N, np.asarray(p.g, dtype=float), p.alpha_m
        k, i3 = np.arange(N), np.arange(3)
        ix = np.arange((N + 1) * _DIM).reshape(N + 1, _DIM)
        iu = (N + 1) * _DIM + np.arange(N * _CONTROL).reshape(N, _CONTROL)
        n_var = iu[-1, -1] + 1
        rows = _Rows()
        # --- zero cone: initial state, dynamics, touchdown -----------------------------------
        rows.add(ix[0][:, None], 1.0, np.concatenate([p.r0, p.v0, [math.log(p.m_wet)]]))
        r_next = np.stack([ix[k + 1][:, i3], ix[k][:, i3], ix[k][:, 3 + i3], iu[k][:, i3]], axis=-1).reshape(-1, 4)
        rows.add(r_next, [1.0, -1.0, -dt, -0.5 * dt * dt], np.tile(0.5 * dt * dt * g, N))
        v_next = np.stack([ix[k + 1][:, 3 + i3], ix[k][:, 3 + i3], iu[k][:, i3]], axis=-1).reshape(-1, 3)
        rows.add(v_next, [1.0, -1.0, -dt], np.tile(dt * g, N))
        rows.add(np.stack([ix[k + 1, 6], ix[k, 6], iu[k, 3]], axis=-1), [1.0, -1.0, alpha * dt], 0.0)
        touchdown = rows.add(ix[N, :6][:, None], 1.0, np.concatenate([[0.0, 0.0, 0.0], p.v_f]))
        n_zero = rows.count
        # --- non-negative cone: thrust bounds about z̄_k, dry mass, altitude without a glideslope
        m_bound = np.maximum(p.m_wet - alpha * self.T_max * k * dt, p.m_dry)
        z_bar, upper, lower = np.log(m_bound), self.T_max / m_bound, p.T_min / m_bound
        gamma_z = np.stack([iu[k, 3], ix[k, 6]], axis=-1)
        rows.add(gamma_z, np.stack([np.ones(N), upper], axis=-1), upper * (1.0 + z_bar))      # Γ ≤ upper (1 − (z − z̄))
        rows.add(gamma_z, np.stack([-np.ones(N), -lower], axis=-1), -lower * (1.0 + z_bar))   # Γ ≥ lower (1 − (z − z̄))
        rows.add(ix[:, 6][:, None], -1.0, -math.log(p.m_dry))
        if p.glideslope_deg is None:
            rows.add(ix[:, 2][:, None], -1.0, 0.0)
        cones = [clarabel.ZeroConeT(n_zero), clarabel.NonnegativeConeT(rows.count - n_zero)]
        # --- second-order cones: ‖u_k‖ ≤ Γ_k, then the glideslope (r_z, tan (r_xy − site)) ----
        rows.add(iu[:, [3, 0, 1, 2]].reshape(-1, 1), -1.0, 0.0)
        cones += [clarabel.SecondOrderConeT(4)] * N
        cones += self._pointing(rows, iu, k, dt, t_f)
        site_rows = [np.array([touchdown, touchdown + 1])], [np.eye(2)]
        if p.glideslope_deg is not None:
            tan = math.tan(math.radians(p.glideslope_deg))
            first = rows.add(ix[:N, [2, 0, 1]].reshape(-1, 1), np.tile([-1.0, -tan, -tan], N)[:, None], 0.0)
            site_rows[0].append(first + 3 * k[:, None] + np.array([1, 2]))
            site_rows[1].append(np.broadcast_to(-tan * np.eye(2), (N, 2, 2)))
            cones += [clarabel.SecondOrderConeT(3)] * N
        A, b = rows.matrix(n_var)
        q = np.zeros(n_var)
        q[iu[:, 3]] = dt   # minimum fuel: a bounded, well-posed objective
        where = np.concatenate([r.ravel() for r in site_rows[0]])
        coefs = np.concatenate([c.reshape(-1, 2) for c in site_rows[1]])
        return sp.csc_matrix((n_var, n_var)), q, A, b, cones, (where, coefs)

    def _pointing(self, rows, iu, k, dt, t_f):
        """The attitude's pointing cones (module docstring) as rows ``(e · u / cos θ, u)``; their cones."""
        p = self.problem
        q0 = np.asarray(p.q0 if p.q0 is not None else (1.0, 0.0, 0.0, 0.0), dtype=float)
        w, x, y, z = q0 / np.linalg.norm(q0)
        body_axis = np.array([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)])
        gimbal, rate = math.radians(p.gimbal_max_deg), p.w_max
        from_start = gimbal + rate * (k + 1) * dt   # (N,) bound on the angle from the initial body axis
        from_touchdown = gimbal + rate * (t_f - k * dt)   # (N,) bound on the angle from vertical
        cones = []
        for axis, angles in ((body_axis, from_start), (np.array([0.0, 0.0, 1.0]), from_touchdown)):
            for interval in np.flatnonzero(angles < 0.5 * math.pi - 1e-6):
                u = iu[interval, :3]
                # row 0: −e·u / cos θ; rows 1-3: −u_i (each padded to three entries with zero coefficients)
                rows.add(np.vstack([u, np.repeat(u[:, None], 3, axis=1)]),
                         np.vstack([-axis / math.cos(angles[interval]), np.tile([-1.0, 0.0, 0.0], (3, 1))]), 0.0)
                cones.append(clarabel.SecondOrderConeT(4))
        return cones

    def feasible(self, site, t_f):
        """True when the SOCP of the module docstring is feasible for ``site (2,)`` and ``t_f``."""
        if t_f not in self._socps:
            self._socps[t_f] = self._socp(t_f)
        P, q, A, b, cones, (where, coefs) = self._socps[t_f]
        b = b.copy()
        b[where] = coefs @ np.asarray(site, dtype=float)
        solver = clarabel.DefaultSolver(P, q, A, b, cones, self.settings)
        return str(solver.solve().status) in ("Solved", "AlmostSolved")

    def reachable(self, site):
        """True when ``site (2,)`` is reachable for one of the grid's final times."""
        site = np.asarray(site, dtype=float)
        return any(self.feasible(site, t_f) for t_f in self.t_f_grid)
