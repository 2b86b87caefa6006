"""Successive convexification (SCvx) for the free-final-time 6-DoF powered-descent problem.

Penalized trust region (PTR, Reynolds 2020; Malyuta et al. 2022) in scaled variables
(:mod:`scaling`): each iteration discretizes the dynamics about the reference (:mod:`discretization`)
and solves the convex sub-problem (:mod:`subproblem`)

    min  φ + w_ν ‖ν̂‖₁ + w_Δ ‖ẑ − z̄̂‖₂²

whose solution becomes the next reference (every step is taken; w_Δ sets the step length, and a
hard bound ``|σ − σ̄| ≤ t_f_step σ̄`` damps the early overshoots of t_f).
w_Δ stays at its nominal value; only a solve still cycling after ``escalate_after`` iterations (its
penalized cost no lower than one of the last ``ESCALATE_EVERY`` iterates') has it multiplied by
``escalate_factor``, at most once per ``ESCALATE_EVERY`` iterations and to ``MAX_ESCALATION`` times
the nominal. The nonlinear penalized cost
``J = φ + w_ν Σ ‖(x_{k+1} − flow_k) / s_x‖₁`` and the model's predicted decrease
``(J(z̄) − L(z)) / |J(z̄)|`` (``L`` the convex cost without the proximal term) are recorded per
iteration.

Stopping rule: only at a stationary point, where the sub-problem solved about the reference gives
the reference back, ``max(‖δx̂‖∞, ‖δû‖∞, |δσ̂|) ≤ tol_step · w_Δ,nominal / w_Δ`` in scaled variables
(the residual is the proximal gradient ``2 w_Δ δ``, so an escalated penalty needs a
proportionally smaller step), with the nonlinear defects at most ``tol_defect``: converged. So a
small step cannot come from a penalty holding the iterates back: it is a fixed point of the PTR
map, a KKT point of the discretized problem. With defects left the iterations go on (the L1
penalty keeps pulling them down) until the step falls below ``FIXED_POINT`` times that
tolerance: then the problem is locally infeasible.

Keep-out volumes (:mod:`keep_outs`) are imposed inflated by ``keep_out_margin``; their buffers enter J as
``w_b Σ max(0, 1 − g(p))`` at the constrained points, and that intrusion counts as a defect in every test
below (history ``keep_out``), so a converged solve has none.

Early infeasibility (a stall): from iteration ``2 · stall_window`` on, a solve whose smallest defect
of the last ``stall_window`` iterations is still above ``STALL_DECREASE`` times the smallest
before them (less than a 10 % decrease), and above ``STALL_DEFECT × tol_defect``, ends
``"infeasible: defect stalled ..."`` instead of running to ``max_iterations``: the virtual
control the dynamics need no longer shrinks, whatever the trust penalty. Chosen by measurement
(docs/scvx.md): on ``bench scvx --n 40`` every solve that ended at the iteration limit stalls by
iteration 20–22 and no converged solve meets the test before it converged (the slowest, 28
iterations, plateaus for 8 iterations near defect 0.09 before converging).
"""

import collections
import math
import threading
import time
from dataclasses import dataclass, field
from typing import List

import numpy as np

from difftraj_ros.core import layout as L
from difftraj_ros.core.validation import ConfigError, check_declared, parameter
from difftraj_ros.scvx.clarabel_backend import ClarabelSubproblem  # the default: loaded with the solver
from difftraj_ros.scvx.discretization import discretize
from difftraj_ros.scvx.keep_outs import intrusion
from difftraj_ros.scvx.scaling import Scaling
from difftraj_ros.scvx.subproblem import Structure, fuel_cost
from difftraj_ros.scvx.time_estimate import initial_t_f
from difftraj_ros.vehicle.dynamics import LanderDynamics

BACKENDS = ("clarabel", "cvxpy")


def make_subproblem(backend, structure, virtual_control_weight):
    """The sub-problem of ``structure`` for ``backend`` (one of :data:`BACKENDS`).

    The factory lives here, above both backends (which import :mod:`subproblem`), so no module of
    ``scvx/`` imports one that imports it back.
    """
    if backend == "clarabel":
        return ClarabelSubproblem(structure, virtual_control_weight)
    from difftraj_ros.scvx.cvxpy_backend import CvxpySubproblem  # cvxpy is slow to import: only here
    return CvxpySubproblem(structure, virtual_control_weight)


@dataclass(frozen=True)
class ScvxSettings:
    """Solver settings (``config/scvx.yaml``); bad values are refused here, by name.

    ``trust_penalty`` (``trust_penalty_fuel``) is the nominal w_Δ on the scaled step (:mod:`scaling`),
    ``escalate_after``/``escalate_factor`` its growth on a solve still cycling, ``virtual_control_weight``
    w_ν on the scaled virtual control; ``t_f_step`` the largest relative change of t_f per iteration;
    ``tol_step`` bounds the scaled step at a stationary point,
    ``tol_defect`` the nonlinear defects (physical units) of a converged solution.
    ``inexact_tolerance`` is Clarabel's gap and feasibility tolerance for the sub-problems solved while
    the last step exceeded ``inexact_above × tol_step`` (the first one included); the others, every
    solve that can stop the iterations and a retry of an inexact one that failed use the tight
    :data:`~subproblem.CLARABEL_TOLERANCES` (``inexact_tolerance`` 0: always tight; docs/scvx.md).
    """

    # One iteration is a discretization and an SOCP, 10-40 ms; the planner checks its deadline between them.
    max_iterations: int = parameter(50, "iteration limit", 1, 500)
    virtual_control_weight: float = parameter(1e3, "w_nu, L1 penalty on the scaled virtual control", 1.0, 1e7)
    trust_penalty: float = parameter(0.02, "w_Delta, PTR penalty on the scaled step (minimum time)", 1e-4, 100.0)
    trust_penalty_fuel: float = parameter(0.3, "w_Delta for minimum fuel", 1e-4, 100.0)
    escalate_after: int = parameter(20, "iterations before w_Delta grows on a solve still cycling", 1, 500)
    escalate_factor: float = parameter(4.0, "growth of w_Delta per escalation (every 10 iterations, at most x64)",
                                       1.0, 100.0)
    tol_step: float = parameter(5e-2, "stationary when the sub-problem moves no scaled variable by more than this",
                                1e-6, 10.0)
    tol_defect: float = parameter(3e-5, "converged when the nonlinear defects are below this", 1e-9, 1.0)
    t_f_min: float = parameter(0.2, "least final time (non-dimensional)", 0.01, 100.0)
    t_f_max: float = parameter(30.0, "largest final time (non-dimensional)", 0.1, 1000.0)
    t_f_step: float = parameter(0.4, "largest relative change of t_f per iteration", 0.01, 0.99)
    # The discretization takes 0.47 ms per substep (64: 30 ms, once per iteration; 1e9 allocated 15 GiB).
    rk4_substeps: int = parameter(4, "RK4 substeps per interval in the FOH discretization", 1, 64)
    backend: str = parameter("clarabel", "sub-problem solver: clarabel (matrices assembled directly) or cvxpy "
                                         "(DPP-compiled)", choices=BACKENDS)
    inexact_tolerance: float = parameter(1e-4, "Clarabel gap/feasibility tolerance while the last step exceeds "
                                               "inexact_above x tol_step (0: always tight)", 0.0, 0.1)
    inexact_above: float = parameter(4.0, "step (in tol_step) above which sub-problems are solved inexactly",
                                     1.0, 1000.0)
    stall_window: int = parameter(10, "iterations over which the smallest defect must fall by 10 % (the stall test "
                                      "runs from twice this many on)", 1, 250)
    stall_defect: float = parameter(0.0, "a stall counts only with defects above this (0: STALL_DEFECT x tol_defect)",
                                    0.0, 1.0)
    keep_out_weight: float = parameter(1e3, "w_b, L1 penalty on the keep-out buffers (scvx/keep_outs.py)", 1.0, 1e7)
    keep_out_margin: float = parameter(0.03, "keep-outs imposed with semi-axes this much longer (relative)", 0.0, 1.0)

    def __post_init__(self):
        check_declared(self)
        if not self.t_f_min < self.t_f_max:
            raise ConfigError("t_f_min", f"need t_f_min < t_f_max, got {self.t_f_min} >= {self.t_f_max}")


@dataclass
class Solution:
    """Result of :func:`solve`. ``trajectory`` is ``(K, 17)`` in the layout of :mod:`layout`."""

    converged: bool
    reason: str
    iterations: int
    t_f: float
    trajectory: np.ndarray
    history: List[dict] = field(default_factory=list)
    time_discretize_s: float = 0.0
    time_solve_s: float = 0.0
    solve_time_s: float = 0.0

    @property
    def fuel(self):
        return float(self.trajectory[0, L.M] - self.trajectory[-1, L.M])

    def to_dict(self):
        return {
            "converged": self.converged, "reason": self.reason, "iterations": self.iterations,
            "t_f": self.t_f, "fuel": self.fuel, "trajectory": self.trajectory.tolist(),
            "solve_time_s": self.solve_time_s, "time_discretize_s": self.time_discretize_s,
            "time_solve_s": self.time_solve_s, "history": self.history,
        }


SOLVER_VERSION = "ptr-scaled/2"  # the algorithm of this module; bump when its solutions change


def solver_version():
    """``{"version": SOLVER_VERSION, "clarabel": version}``: what produced a solution (dataset metadata)."""
    from importlib.metadata import version
    return {"version": SOLVER_VERSION, "clarabel": version("clarabel")}


_SUBPROBLEMS = threading.local()  # per thread: a sub-problem's data is mutated in place
# Sub-problems kept per thread, least recently used out: a planner uses two structures (fixed and free
# site); each takes ~3.5 MiB, so the cache stays under ~60 MiB whatever the sets do.
SUBPROBLEM_CACHE = 16
ESCALATE_EVERY = 10  # the window of the cycling test, and the least gap between two escalations
MAX_ESCALATION = 64.0  # w_Δ grows to at most this multiple of its nominal value
FIXED_POINT = 0.01  # a step below this fraction of tol_step with defects left: stationary, infeasible
STALL_DECREASE = 0.9  # ... below this fraction of the smallest before them, or the solve has stalled
STALL_DEFECT = 10.0  # a stall counts only with defects above this multiple of tol_defect


def _stalled(defects, floor, window):
    """The smallest defect of the last ``window`` iterations when the solve has stalled (module docstring),
    else None. ``defects``: one per iteration so far; ``floor``: the least defect that counts."""
    if len(defects) < 2 * window:
        return None
    recent, before = min(defects[-window:]), min(defects[:-window])
    return recent if recent > STALL_DECREASE * before and recent > floor else None


def _subproblem(problem, settings):
    """The sub-problem for this structure and backend, built once per thread and reused. The
    virtual-control weight is a number of the cached problem, not part of its key: a changed weight
    rebuilds it in place of the old one. At most :data:`SUBPROBLEM_CACHE` stay (LRU)."""
    cache = _SUBPROBLEMS.__dict__.setdefault("lru", collections.OrderedDict())
    key = (Structure.of(problem), settings.backend)
    sub = cache.pop(key, None)
    if sub is None or sub.w_nu != settings.virtual_control_weight:
        sub = make_subproblem(settings.backend, key[0], settings.virtual_control_weight)
    cache[key] = sub
    while len(cache) > SUBPROBLEM_CACHE:
        cache.popitem(last=False)
    return sub


def straight_line_guess(problem, t_f=None):
    """Szmuk's initialization: states interpolated between the boundary conditions, hover thrust.

    Returns ``(trajectory (K, 17), t_f)`` with ``t_f`` from :func:`~time_estimate.initial_t_f` unless
    given (on ``bench scvx --n 100`` it takes the median iterations from 12 to 10 against the constant
    ``problem.t_f_guess``, docs/scvx.md).
    Attitude is interpolated (then normalized) from q0 to q_f, mass from m_wet to the mass after
    hovering for ``t_f``.
    """
    t_f = initial_t_f(problem) if t_f is None else float(t_f)
    K = problem.K
    s = np.linspace(0.0, 1.0, K)[:, None]
    x0 = problem.x0
    site = problem.landing_site if problem.landing_site is not None else tuple(problem.box.clip(problem.r0[:2]))
    X = (1 - s) * x0 + s * np.append(problem.final_state(site), 0.0)
    X[:, L.Q] /= np.linalg.norm(X[:, L.Q], axis=1, keepdims=True)
    g = float(np.linalg.norm(problem.g))
    hover = np.clip(problem.m_wet * g, problem.T_min, problem.T_max)
    m_end = max(problem.m_wet - problem.alpha_m * hover * t_f, problem.m_dry)
    X[:, L.M] = (1 - s[:, 0]) * problem.m_wet + s[:, 0] * m_end
    U = np.zeros((K, 3))
    U[:, 2] = np.clip(X[:, L.M] * g, problem.T_min, problem.T_max)
    return np.hstack([X, U]), t_f


def estimate_t_f(trajectory):
    """Final time implied by a ``(K, 17)`` trajectory without one: least squares on
    ``r_{k+1} − r_k ≈ Δt (v_k + v_{k+1}) / 2``."""
    dr = np.diff(trajectory[:, L.R], axis=0)
    v_mean = 0.5 * (trajectory[1:, L.V] + trajectory[:-1, L.V])
    denom = float(np.sum(v_mean * v_mean))
    dt = float(np.sum(dr * v_mean)) / denom if denom > 1e-12 else 0.0
    return dt * (trajectory.shape[0] - 1)


def project_guess(problem, trajectory):
    """Impose the boundary conditions and thrust bounds on a guess (e.g. a diffusion sample).

    Thrust is moved into the gimbal cone (same azimuth, on the cone's edge) and its norm clipped
    to ``[T_min, T_max]``: the linearized lower bound ``d_k · T_k ≥ T_min`` with a direction ``d_k``
    outside the cone would make the first sub-problem infeasible.
    """
    z = np.array(trajectory, dtype=float, copy=True)
    fixed = problem.constrained_initial_state
    z[0, fixed] = problem.x0[fixed]
    site = problem.landing_site if problem.landing_site is not None else problem.box.clip(z[-1, L.R_XY])
    z[-1, :L.M] = problem.final_state(site)
    z[:, L.Q] /= np.maximum(np.linalg.norm(z[:, L.Q], axis=1, keepdims=True), 1e-9)
    z[-1, L.T_XY] = 0.0
    thrust = z[:, L.T]
    norms = np.linalg.norm(thrust, axis=1)
    outside = thrust[:, 2] < problem.cos_gimbal_max * norms
    lateral = np.linalg.norm(thrust[:, 0:2], axis=1)
    azimuth = thrust[:, 0:2] / np.maximum(lateral, 1e-12)[:, None]
    sin_gimbal = math.sqrt(max(0.0, 1.0 - problem.cos_gimbal_max ** 2))
    thrust[outside, 0:2] = (norms * sin_gimbal)[outside, None] * azimuth[outside]
    thrust[outside, 2] = norms[outside] * problem.cos_gimbal_max
    norms = np.linalg.norm(z[:, L.T], axis=1, keepdims=True)
    z[:, L.T] *= np.clip(norms, problem.T_min, problem.T_max) / np.maximum(norms, 1e-9)
    return z


def solve(problem, initial_guess=None, t_f_guess=None, settings=None, should_stop=None):
    """Solve ``problem`` by SCvx; ``initial_guess`` is a ``(K, 17)`` trajectory (physical units).

    Without a guess, :func:`straight_line_guess`. ``t_f_guess`` defaults to the value implied by
    the guess (:func:`estimate_t_f`), or without a guess :func:`~time_estimate.initial_t_f`.
    ``should_stop()`` (optional) is asked before every iteration; when it returns true the solve ends
    unconverged with reason ``"stopped"`` (a caller's deadline or cancel request).
    """
    settings = settings or ScvxSettings()
    start = time.perf_counter()
    X, U, sigma = _first_reference(problem, initial_guess, t_f_guess, settings)
    iterations = _Iterations(problem, settings, X, U, sigma)
    converged, reason, count = iterations.run(should_stop)
    return iterations.solution(converged, reason, count, start)


def _first_reference(problem, initial_guess, t_f_guess, settings):
    """The first reference ``(X, U, sigma)``: the projected guess (or :func:`straight_line_guess`) and its
    final time, ``problem.t_f_guess`` when that is outside ``[t_f_min, t_f_max]``."""
    if initial_guess is None:
        guess, sigma = straight_line_guess(problem, t_f_guess)
    else:
        guess = np.asarray(initial_guess, dtype=float)
        if guess.shape != (problem.K, L.CHANNELS) or not np.all(np.isfinite(guess)):
            raise ValueError(f"initial_guess must be a finite ({problem.K}, {L.CHANNELS}) array, got {guess.shape}")
        guess = project_guess(problem, guess)
        sigma = estimate_t_f(guess) if t_f_guess is None else float(t_f_guess)
    if not settings.t_f_min <= sigma <= settings.t_f_max:
        sigma = problem.t_f_guess
    return guess[:, :L.STATE_DIM], guess[:, L.STATE_DIM:], sigma


def _final_time(U, sigma):
    """The minimum-time objective φ = t_f (the fuel objective is :func:`~subproblem.fuel_cost`)."""
    return sigma


class _Iterations:
    """One solve's PTR iterations (module docstring): the reference ``(X, U, sigma)`` and its discretization,
    the trust penalty w_Δ and its escalations, the history and the time spent discretizing and solving.

    :meth:`run` repeats :meth:`solve_subproblem`, :meth:`take_step`, :meth:`stop_reason` and :meth:`escalate`.
    """

    def __init__(self, problem, settings, X, U, sigma):
        self.settings = settings
        self.dynamics = LanderDynamics(problem)
        self.scaling = Scaling.of(problem)
        self.sub = _subproblem(problem, settings)
        self.keep_outs = tuple(volume.inflated(settings.keep_out_margin) for volume in problem.keep_outs)
        self.sub.set_problem(problem, self.scaling, self.keep_outs, settings.keep_out_weight)
        self.w_nominal = settings.trust_penalty if problem.objective == "time" else settings.trust_penalty_fuel
        self.w_delta, self.last_escalation = self.w_nominal, 0
        self.phi = _final_time if problem.objective == "time" else fuel_cost
        self.t_disc = self.t_solve = 0.0
        self.X, self.U, self.sigma = X, U, sigma
        self.disc, _, _, self.J_ref = self.linearize()
        self.history, self.step = [], math.inf

    def linearize(self):
        """Discretization about the reference, its defects ``(K−1, 14)``, largest keep-out intrusion and
        penalized cost J."""
        X, U, sigma = self.X, self.U, self.sigma
        t0 = time.perf_counter()
        disc = discretize(self.dynamics, X, U, sigma, self.settings.rk4_substeps)
        self.t_disc += time.perf_counter() - t0
        defects, inside = X[1:] - disc.x_next, intrusion(self.keep_outs, X, sigma)
        J = (self.phi(U, sigma) + self.settings.virtual_control_weight * float(np.abs(defects / self.scaling.x).sum())
             + self.settings.keep_out_weight * inside.sum())
        return disc, defects, float(inside.max(initial=0.0)), J

    def run(self, should_stop):
        """Iterate until a stopping rule holds: ``(converged, reason, iterations)``."""
        iteration = 0
        for iteration in range(1, self.settings.max_iterations + 1):
            if should_stop is not None and should_stop():
                return False, "stopped", iteration
            result, inexact = self.solve_subproblem()
            if result.X is None:
                self.history.append({"iteration": iteration, "status": result.status})
                return False, f"convex sub-problem {result.status}", iteration
            reason = self.stop_reason(self.take_step(iteration, result, inexact), inexact)
            if reason is not None:
                return reason == "converged", reason, iteration
            self.escalate(iteration)
        return False, "iteration limit reached", iteration

    def solve_subproblem(self):
        """The sub-problem about the reference, solved: ``(result, inexact)``. Far from a stationary point
        (the last step large) an inexact solve is enough; one that fails even loosely is solved tight."""
        settings, sigma = self.settings, self.sigma
        sigma_bounds = (max(settings.t_f_min, (1.0 - settings.t_f_step) * sigma),
                        min(settings.t_f_max, (1.0 + settings.t_f_step) * sigma))
        self.sub.set_reference(self.X, self.U, sigma, self.disc, self.w_delta, sigma_bounds)
        inexact = settings.inexact_tolerance > 0 and self.step > settings.inexact_above * settings.tol_step
        t0 = time.perf_counter()
        result = self.sub.solve(settings.inexact_tolerance if inexact else None)
        if result.X is None and inexact:  # not solved even loosely: the tight solve decides
            inexact, result = False, self.sub.solve()
        self.t_solve += time.perf_counter() - t0
        return result, inexact

    def take_step(self, iteration, result, inexact):
        """Make the sub-problem's solution the reference and record the iteration; returns its defect."""
        self.step = self.scaling.step(result.X, result.U, result.sigma, self.X, self.U, self.sigma)
        predicted = (self.J_ref - result.linear_cost) / max(abs(self.J_ref), 1.0)
        self.X, self.U, self.sigma = result.X, result.U, result.sigma
        self.disc, defects, keep_out, self.J_ref = self.linearize()
        defect = max(float(np.abs(defects).max()), keep_out)   # a keep-out intrusion counts as a defect
        self.history.append({"iteration": iteration, "cost": self.J_ref, "model_cost": result.linear_cost,
                             "t_f": self.sigma, "virtual_control": float(np.abs(result.nu).sum()), "defect": defect,
                             "step": self.step, "predicted_decrease": predicted, "trust_penalty": self.w_delta,
                             "status": result.status, "ipm_iterations": result.ipm_iterations, "inexact": inexact,
                             "keep_out": keep_out})
        return defect

    def stop_reason(self, defect, inexact):
        """Why the iterations end after this step (``"converged"``, locally infeasible, stalled), or None."""
        settings = self.settings
        # The stationarity residual is the proximal gradient 2 w_Δ δ: with a grown w_Δ the step must be
        # smaller in proportion, so a penalty that holds the iterates back can never pass for a fixed point.
        # Only a tight sub-problem can stop the iterations (after a small inexact step the next one is tight).
        tol_step = settings.tol_step * self.w_nominal / self.w_delta
        if not inexact and self.step <= tol_step and defect <= settings.tol_defect:
            return "converged"  # stationary and dynamically feasible
        if not inexact and self.step <= FIXED_POINT * tol_step:
            # The iterates no longer move at all yet defects remain: locally infeasible.
            return f"infeasible: stationary with defect {defect:.3g} (virtual control did not vanish)"
        stalled = _stalled([h["defect"] for h in self.history if "defect" in h],
                           max(settings.stall_defect, STALL_DEFECT * settings.tol_defect), settings.stall_window)
        if stalled is not None:
            return (f"infeasible: defect stalled at {stalled:.3g} (no {100 * (1 - STALL_DECREASE):.0f} % decrease "
                    f"in the last {settings.stall_window} iterations)")
        return None

    def escalate(self, iteration):
        """Cycling (a cost no better than one of the last iterates') after ``escalate_after``: damp it, w_Δ
        times ``escalate_factor`` (at most every :data:`ESCALATE_EVERY` iterations, to :data:`MAX_ESCALATION`)."""
        settings = self.settings
        recent = [h["cost"] for h in self.history[-ESCALATE_EVERY:-1]]
        if (iteration >= max(settings.escalate_after, self.last_escalation + ESCALATE_EVERY)
                and self.J_ref >= min(recent)):
            self.w_delta = min(self.w_delta * settings.escalate_factor, MAX_ESCALATION * self.w_nominal)
            self.last_escalation = iteration

    def solution(self, converged, reason, iterations, start):
        """The :class:`Solution` of the current reference (``start``: the solve's perf_counter start)."""
        return Solution(converged=converged, reason=reason, iterations=iterations, t_f=float(self.sigma),
                        trajectory=np.hstack([self.X, self.U]), history=self.history,
                        time_discretize_s=self.t_disc, time_solve_s=self.t_solve,
                        solve_time_s=time.perf_counter() - start)
