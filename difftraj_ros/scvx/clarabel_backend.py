"""The SCvx sub-problem assembled directly as sparse matrices and handed to Clarabel's own API.

The SOCP that :mod:`subproblem` states (and :mod:`cvxpy_backend` writes in cvxpy), in Clarabel's
standard form

    minimize ½ ẑᵀ P ẑ + qᵀ ẑ   subject to   A ẑ + s = b,   s ∈ {0}ᵐ¹ × ℝ₊ᵐ² × SOC × … × SOC

over the scaled variables (:mod:`scaling`) ``ẑ = [x̂ (K·14), û (K·3), σ̂, ν̂⁺ ((K−1)·14), ν̂⁻ ((K−1)·14)]``
with the virtual control ``ν̂ = ν̂⁺ − ν̂⁻`` split so its L1 norm is linear, and for minimum fuel the
thrust-norm epigraph ``τ̂ (K)``, ``‖ûₖ‖ ≤ τ̂ₖ``, and with keep-outs their buffers ``b (n·(2K−1))``
(:mod:`keep_outs`). Rows, in cone order:

- zero cone: the fixed initial state, the touchdown state, no lateral thrust at touchdown, and the
  FOH dynamics of each interval divided row-wise by ``s_x`` (``x̂_{k+1} − Âₖ x̂ₖ − … − ν̂ₖ = zₖ / s_x``);
- non-negative cone: ``m ≥ m_dry``, the linearized ``dₖ · uₖ ≥ T_min``, this iteration's bounds on
  σ, the landing box (free site), ``ν̂± ≥ 0`` and the linearized keep-outs with ``b ≥ 0``;
- second-order cones per node: ``‖u‖ ≤ T_max``, ``cos γ_max ‖u‖ ≤ u_z``, ``‖q_xy‖ ≤ sin(θ_max/2)``,
  ``‖ω‖ ≤ ω_max``, the fuel epigraph, and with a glideslope ``tan γ ‖r_xy − r_K,xy‖ ≤ r_z``
  (nodes 0 … K−2).

Everything but the dynamics block, the thrust directions, the keep-out rows and the σ bounds is assembled once per
problem; an iteration only writes those values and ``q`` (objective and the proximal term's linear
part), and one Clarabel solver per problem takes them in place (``DefaultSolver.update``, same
sparsity). No compilation: a fresh process solves its first sub-problem in milliseconds.
"""

import clarabel
import numpy as np
import scipy.sparse as sp

from difftraj_ros.core import layout as L
from difftraj_ros.scvx import keep_outs as KO
from difftraj_ros.scvx.subproblem import SubproblemResult, clarabel_tolerances, fuel_model

N, P_ = L.STATE_DIM, L.CONTROL_DIM
ACCEPTED = {"Solved": "optimal", "AlmostSolved": "optimal_inaccurate"}


class ClarabelSubproblem:
    """The sub-problem of one problem *structure* (:class:`~subproblem.Structure`) for Clarabel."""

    def __init__(self, structure, virtual_control_weight):
        self.structure, self.w_nu = structure, virtual_control_weight
        K = structure.K
        self.ix = np.arange(K * N).reshape(K, N)                    # x̂ columns
        self.iu = K * N + np.arange(K * P_).reshape(K, P_)          # û columns
        self.isig = K * (N + P_)                                    # σ̂ column
        self.inu_p = self.isig + 1 + np.arange((K - 1) * N).reshape(K - 1, N)
        self.inu_m = self.inu_p + (K - 1) * N
        self.itau = self.inu_m[-1, -1] + 1 + np.arange(K if structure.objective == "fuel" else 0)
        self.n_points = 2 * K - 1   # keep-out points (keep_outs.point_weights)
        first_buffer = int(self.inu_m[-1, -1]) + 1 + len(self.itau)
        self.ibuf = first_buffer + np.arange(structure.keep_outs * self.n_points).reshape(-1, self.n_points)
        self.n_var = first_buffer + self.ibuf.size
        self.settings = clarabel.DefaultSettings()
        self.settings.verbose = False
        # Measured on K = 20 sub-problems: iterative refinement costs ~30 % of the solve and changes the
        # solution by ~1e-6 (scaled); presolve off lets one solver take new data each iteration.
        self.settings.iterative_refinement_enable = False
        self.settings.presolve_enable = False
        self.tolerance = "unset"

    def set_problem(self, problem, scaling, keep_outs=(), keep_out_weight=0.0):
        """Assemble everything that stays fixed over the iterations of one solve. ``keep_outs``: the
        volumes as imposed (``structure.keep_outs`` of them), their buffers weighted ``keep_out_weight``."""
        self.scaling, self.problem = scaling, problem
        self.keep_outs, self.w_buffer = tuple(keep_outs), float(keep_out_weight)
        if len(self.keep_outs) != self.structure.keep_outs:
            raise ValueError(f"expected {self.structure.keep_outs} keep-out volumes, got {len(self.keep_outs)}")
        self._static(problem, scaling)
        self.solver, self.solver_w_delta = None, None
        self.A_indptr = self.A_indices = None

    def _static(self, problem, scaling):
        """Build the static triplets (all cones) once; the dynamics entries come per iteration."""
        s, K, sx, su = self.structure, self.structure.K, scaling.x, scaling.u
        ix, iu, k_all = self.ix, self.iu, np.arange(K)
        rows, cols, vals, b, cones = [], [], [], [], []
        count = [0]

        def block(r, c, v, rhs):
            r = np.asarray(r, int)
            rows.append(r.ravel() + count[0])
            cols.append(np.asarray(c, int).ravel())
            vals.append(np.broadcast_to(np.asarray(v, float), r.shape).ravel())
            b.append(np.asarray(rhs, float).ravel())
            count[0] += len(b[-1])

        # --- zero cone -------------------------------------------------------------------
        fixed = problem.constrained_initial_state
        block(np.arange(len(fixed)), ix[0, fixed], sx[fixed], problem.x0[fixed])
        final = np.arange(L.TOUCHDOWN.start if s.free_site else 0, L.TOUCHDOWN.stop)
        x_final = problem.final_state(problem.landing_site or (0.0, 0.0))
        block(np.arange(len(final)), ix[K - 1, final], sx[final], x_final[final])
        lateral = np.arange(L.T_XY.start, L.T_XY.stop) - L.STATE_DIM
        block(np.arange(len(lateral)), iu[K - 1, lateral], su[lateral], np.zeros(len(lateral)))
        self.dyn_first = count[0]
        r = np.arange((K - 1) * N)
        nu_p, nu_m = self.inu_p.ravel(), self.inu_m.ravel()
        rows.append(np.concatenate([r, r, r]) + count[0])
        cols.append(np.concatenate([ix[1:].ravel(), nu_p, nu_m]))
        vals.append(np.concatenate([np.ones(len(r)), -np.ones(len(r)), np.ones(len(r))]))
        b.append(np.zeros(len(r)))  # z_k / s_x, written per iteration
        count[0] += len(r)
        n_zero = count[0]
        # --- non-negative cone -------------------------------------------------------------
        block(k_all, ix[:, L.M], -sx[L.M], np.full(K, -problem.m_dry))
        self.tmin_first = count[0]
        block(np.zeros((0,)), np.zeros((0,)), 0.0, np.full(K, -problem.T_min))  # −dₖ·uₖ ≤ −T_min: per iteration
        self.sigma_rows = count[0]  # σ ≤ high, −σ ≤ −low: the bounds are written per iteration
        block([0, 1], [self.isig, self.isig], [scaling.sigma, -scaling.sigma], [0.0, 0.0])
        if s.free_site:
            box = problem.box
            block(np.arange(4), ix[K - 1, [0, 0, 1, 1]], np.array([1.0, -1.0, 1.0, -1.0]) * sx[L.R_XY.start],
                  [box.x_max, -box.x_min, box.y_max, -box.y_min])
        m = (K - 1) * N
        block(np.arange(2 * m), np.concatenate([nu_p, nu_m]), -1.0, np.zeros(2 * m))
        self.keep_out_first = count[0]   # −G·p − b ≤ −h: the G entries and h per iteration
        block(np.arange(self.ibuf.size), self.ibuf.ravel(), -1.0, np.zeros(self.ibuf.size))
        block(np.arange(self.ibuf.size), self.ibuf.ravel(), -1.0, np.zeros(self.ibuf.size))  # b ≥ 0
        n_nonneg = count[0] - n_zero
        cones += [clarabel.ZeroConeT(n_zero), clarabel.NonnegativeConeT(n_nonneg)]
        cones += self._second_order_cones(problem, scaling, block)
        self.static = (np.concatenate(rows), np.concatenate(cols), np.concatenate(vals))
        self.b = np.concatenate(b)
        self.cones, self.n_rows = cones, count[0]
        self._iteration_pattern()

    def _second_order_cones(self, problem, scaling, block):
        """The second-order cones, one per node and bound (``s = b − A ẑ = (bound, vector)``), through
        ``block``; returns their cones in order."""
        s, K, sx, su = self.structure, self.structure.K, scaling.x, scaling.u
        ix, iu, cones = self.ix, self.iu, []
        cos_g = max(problem.cos_gimbal_max, 0.0)
        for k in range(K):
            block(np.arange(1, 4), iu[k], -su, [problem.T_max, 0.0, 0.0, 0.0])
            block(np.array([0, 1, 2, 3]), iu[k, [2, 0, 1, 2]], -su[[2, 0, 1, 2]] * np.array([1.0, cos_g, cos_g, cos_g]),
                  np.zeros(4))
            block(np.arange(1, 3), ix[k, L.Q_XY], -sx[L.Q_XY], [problem.tilt_bound, 0.0, 0.0])
            block(np.arange(1, 4), ix[k, L.W], -sx[L.W], [problem.w_max, 0.0, 0.0, 0.0])
            cones += [clarabel.SecondOrderConeT(4), clarabel.SecondOrderConeT(4),
                      clarabel.SecondOrderConeT(3), clarabel.SecondOrderConeT(4)]
        for k, tau in enumerate(self.itau):  # minimum fuel: ‖ûₖ‖ ≤ τ̂ₖ
            block(np.arange(4), np.concatenate([[tau], iu[k]]), -1.0, np.zeros(4))
            cones.append(clarabel.SecondOrderConeT(4))
        if s.glideslope:
            tan, sr = problem.tan_glideslope, sx[L.R_Z]
            for k in range(K - 1):
                block(np.array([0, 1, 2, 1, 2]), [ix[k, L.R_Z], ix[k, 0], ix[k, 1], ix[K - 1, 0], ix[K - 1, 1]],
                      np.array([-1.0, -tan, -tan, tan, tan]) * sr, np.zeros(3))
                cones.append(clarabel.SecondOrderConeT(3))
        return cones

    def _iteration_pattern(self):
        """The entries written per iteration: dynamics rows × [x̂ₖ, ûₖ, ûₖ₊₁, σ̂] and the T_min rows × ûₖ;
        the virtual-control penalty of the linear cost."""
        K, ix, iu = self.structure.K, self.ix, self.iu
        kk = np.arange(K - 1)
        dyn_cols = np.concatenate([np.broadcast_to(ix[:-1, None, :], (K - 1, N, N)),
                                   np.broadcast_to(iu[:-1, None, :], (K - 1, N, P_)),
                                   np.broadcast_to(iu[1:, None, :], (K - 1, N, P_)),
                                   np.full((K - 1, N, 1), self.isig)], axis=2)
        dyn_rows = np.broadcast_to(self.dyn_first + kk[:, None, None] * N + np.arange(N)[None, :, None],
                                   dyn_cols.shape)
        tmin_rows = np.broadcast_to(self.tmin_first + np.arange(K)[:, None], (K, P_))
        ko_rows, ko_cols = self._keep_out_pattern()
        self.dynamic_rows = np.concatenate([dyn_rows.ravel(), tmin_rows.ravel(), ko_rows])
        self.dynamic_cols = np.concatenate([dyn_cols.ravel(), iu.ravel(), ko_cols])
        self.q_penalty = np.zeros(self.n_var)
        self.q_penalty[self.inu_p.ravel()] = self.q_penalty[self.inu_m.ravel()] = self.w_nu
        self.q_penalty[self.ibuf.ravel()] = self.w_buffer
        self.n_prox = self.isig + 1

    def _keep_out_pattern(self):
        """Rows and columns of the keep-out entries: row ``(i, j)`` (volume, point) × the position columns
        of the nodes in ``W_r``'s row j and the velocity columns of those in ``W_v``'s (:mod:`keep_outs`)."""
        W_r, W_v = KO.point_weights(self.structure.K)
        self.ko_r, self.ko_v = np.nonzero(W_r), np.nonzero(W_v)
        self.ko_wr, self.ko_wv = W_r[self.ko_r], W_v[self.ko_v]
        volume = np.arange(self.structure.keep_outs)[:, None, None]
        rows, cols = [], []
        for (j, k), channel in ((self.ko_r, L.R), (self.ko_v, L.V)):
            shape = (self.structure.keep_outs, len(j), 3)
            rows.append(np.broadcast_to(self.keep_out_first + volume * self.n_points + j[None, :, None], shape))
            cols.append(np.broadcast_to(self.ix[k][:, channel][None], shape))
        return np.concatenate([r.ravel() for r in rows]), np.concatenate([c.ravel() for c in cols])

    def _keep_out_values(self, X_ref, sigma_ref):
        """The keep-out entries (in :meth:`_keep_out_pattern`'s order) and ``b`` rows ``−h`` about the reference."""
        if not self.keep_outs:
            return np.zeros(0), np.zeros(0)
        lin, sx = KO.linearize(self.keep_outs, X_ref, sigma_ref), self.scaling.x
        (jr, _), (jv, _) = self.ko_r, self.ko_v
        values_r = -lin.G_r[:, jr, :] * self.ko_wr[None, :, None] * sx[L.R]
        values_v = -lin.G_v[:, jv, :] * self.ko_wv[None, :, None] * sx[L.V]
        return np.concatenate([values_r.ravel(), values_v.ravel()]), -lin.h.ravel()

    def set_reference(self, X_ref, U_ref, sigma_ref, disc, w_delta, sigma_bounds):
        """Load the linearization about the reference, the proximal weight ``w_Δ`` and this
        iteration's ``(low, high)`` bounds on σ."""
        sc, K = self.scaling, self.structure.K
        sx, su = sc.x, sc.u
        # row i of interval k divided by s_x[i]; column j multiplied by the scale of its variable
        dyn = -np.concatenate([disc.A * sx[None, None, :], disc.B_minus * su, disc.B_plus * su,
                               disc.Sigma[:, :, None] * sc.sigma], axis=2) / sx[None, :, None]
        norms = np.linalg.norm(U_ref, axis=1, keepdims=True)
        direction = np.where(norms > 1e-9, U_ref / np.maximum(norms, 1e-9), np.array([0.0, 0.0, 1.0]))
        rows, cols, vals = self.static
        ko_values, ko_b = self._keep_out_values(X_ref, sigma_ref)
        A = sp.csc_matrix((np.concatenate([vals, dyn.ravel(), (-direction * su).ravel(), ko_values]),
                           (np.concatenate([rows, self.dynamic_rows]), np.concatenate([cols, self.dynamic_cols]))),
                          shape=(self.n_rows, self.n_var))
        b = self.b.copy()
        b[self.dyn_first:self.dyn_first + (K - 1) * N] = (disc.z / sx).ravel()
        b[self.sigma_rows], b[self.sigma_rows + 1] = sigma_bounds[1], -sigma_bounds[0]
        b[self.keep_out_first:self.keep_out_first + ko_b.size] = ko_b
        # the objective φ as q_objective · ẑ + offset: σ, or the fuel model of subproblem.fuel_model
        self.q_objective, self.objective_offset = np.zeros(self.n_var), 0.0
        if self.structure.objective == "time":
            self.q_objective[self.isig] = sc.sigma
        else:
            c, g, self.objective_offset = fuel_model(U_ref, sigma_ref)
            self.q_objective[self.itau], self.q_objective[self.isig] = c * su[0], g * sc.sigma
        X_hat, U_hat, sigma_hat = sc.scale(X_ref, U_ref, sigma_ref)
        q = self.q_objective + self.q_penalty
        q[:self.n_prox] -= 2.0 * w_delta * np.concatenate([X_hat.ravel(), U_hat.ravel(), [sigma_hat]])
        self.data = (w_delta, q, A, b)

    def _set_tolerance(self, tolerance):
        """Clarabel's gap and feasibility tolerances (:func:`~subproblem.clarabel_tolerances`); true if changed."""
        if tolerance == self.tolerance:
            return False
        for name, value in clarabel_tolerances(tolerance).items():
            setattr(self.settings, name, value)
        self.tolerance = tolerance
        return True

    def solve(self, tolerance=None):
        """Solve with the loaded data: the first time per problem (or new w_Δ) a new Clarabel solver,
        then new ``q``, ``A``, ``b`` for the same one (same sparsity, no new symbolic factorization).
        ``tolerance``: Clarabel's gap and feasibility tolerances, default the tight ones."""
        w_delta, q, A, b = self.data
        new_tolerance = self._set_tolerance(tolerance)
        if (self.solver is None or w_delta != self.solver_w_delta or not np.array_equal(A.indptr, self.A_indptr)
                or not np.array_equal(A.indices, self.A_indices)):
            diag = np.zeros(self.n_var)
            diag[:self.n_prox] = 2.0 * w_delta
            P = sp.diags(diag, format="csc")
            self.solver, self.solver_w_delta = clarabel.DefaultSolver(P, q, A, b, self.cones, self.settings), w_delta
            self.A_indptr, self.A_indices = A.indptr.copy(), A.indices.copy()
        else:
            if new_tolerance:
                self.solver.update(settings=self.settings)
            # A's non-zeros only, in the solver's CSC order (checked above), and as lists: the binding
            # reads a list ~4x faster than a NumPy array (0.4-0.6 ms a call instead of 1.7-2.2 ms, docs/scvx.md)
            self.solver.update(q=q.tolist(), A=A.data.tolist(), b=b.tolist())
        solution = self.solver.solve()
        status = ACCEPTED.get(str(solution.status))
        if status is None:
            return SubproblemResult(status=str(solution.status).lower(), ipm_iterations=solution.iterations)
        z, sc = np.asarray(solution.x), self.scaling
        X = z[self.ix] * sc.x
        U = z[self.iu] * sc.u
        nu_hat = z[self.inu_p] - z[self.inu_m]
        sigma = float(z[self.isig] * sc.sigma)
        phi = float(self.q_objective @ z) + self.objective_offset
        return SubproblemResult(status=status, X=X, U=U, sigma=sigma, nu=nu_hat * sc.x,
                                linear_cost=phi + self.w_nu * float(np.abs(nu_hat).sum())
                                + self.w_buffer * float(z[self.ibuf].sum()),
                                ipm_iterations=solution.iterations)
