"""Successive convexification (SCvx) for the free-final-time 6-DoF powered-descent problem.

Each iteration discretizes the dynamics about the reference (:mod:`discretization`), solves the
convex sub-problem (:mod:`subproblem`) and judges the step with the SCvx ratio test of Mao,
Szmuk & Açıkmeşe as used by Szmuk & Açıkmeşe 2018:

    J(z)  = φ(z) + w_ν Σ_k ‖x_{k+1} − flow_k(z)‖₁        (nonlinear penalized cost)
    L(z)  = φ(z) + w_ν Σ_k ‖ν_k‖₁                         (its convex model)
    ρ     = (J(z̄) − J(z)) / (J(z̄) − L(z))

with ``φ = t_f`` (minimum time) or ``(m_wet − m_K)/α_m = ∫‖T‖dt`` (minimum fuel). ``ρ < ρ₀``: reject and
shrink the radius; ``ρ < ρ₁``: accept and shrink; ``ρ ≥ ρ₂``: accept and grow; else accept.
The ratio test is optional (``ratio_test``); by default every step is taken and the paper's soft
trust-region penalty sets the step length. Converged when the step (max node change) or the
relative change of t_f (fuel) is small and the nonlinear defects are below ``tol_defect``;
when the cost stalls with defects left, the penalty grows by ``polish_factor``. Infeasible when
the step vanishes with virtual control above ``tol_infeasible`` left.
"""

import threading
import time
from dataclasses import dataclass, field
from typing import List

import numpy as np

from difftraj_ros.core import layout as L
from difftraj_ros.core.validation import ConfigError
from difftraj_ros.scvx.discretization import discretize
from difftraj_ros.vehicle.dynamics import LanderDynamics
from difftraj_ros.scvx.subproblem import Structure, Subproblem


@dataclass(frozen=True)
class ScvxSettings:
    """Solver settings (``config/scvx.yaml``)."""

    max_iterations: int = 30
    virtual_control_weight: float = 1e4
    trust_radius: float = 2.0
    trust_radius_sigma_scale: float = 4.0
    trust_penalty: float = 1.0
    polish_factor: float = 10.0
    trust_radius_min: float = 1e-5
    trust_radius_max: float = 20.0
    ratio_test: bool = False
    rho0: float = 0.0
    rho1: float = 0.25
    rho2: float = 0.9
    shrink: float = 2.0
    grow: float = 3.2
    tol_step: float = 1e-3
    tol_cost: float = 1e-2
    tol_defect: float = 1e-5
    tol_infeasible: float = 1e-4
    t_f_min: float = 0.2
    t_f_max: float = 30.0
    rk4_substeps: int = 4

    def __post_init__(self):
        if not self.rho0 <= self.rho1 < self.rho2 < 1:
            raise ConfigError("rho0", "need rho0 <= rho1 < rho2 < 1")
        if self.shrink <= 1 or self.grow <= 1:
            raise ConfigError("shrink", "shrink and grow factors must exceed 1")
        if not 0 < self.t_f_min < self.t_f_max:
            raise ConfigError("t_f_min", "need 0 < t_f_min < t_f_max")
        for name in ("virtual_control_weight", "trust_radius", "trust_radius_min", "tol_step", "tol_defect"):
            if not getattr(self, name) > 0:
                raise ConfigError(name, "must be positive")
        if self.max_iterations < 1 or self.rk4_substeps < 1:
            raise ConfigError("max_iterations", "max_iterations and rk4_substeps must be >= 1")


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


_SUBPROBLEMS = threading.local()  # per thread: a Subproblem's Parameters are mutated in place
MAX_TRUST_PENALTY = 1e6  # beyond this the SOCP becomes badly scaled for Clarabel


def _subproblem(problem, settings):
    """The compiled sub-problem for this structure, built once per thread and reused."""
    key = (Structure.of(problem), settings.virtual_control_weight, settings.t_f_min, settings.t_f_max,
           settings.trust_radius_sigma_scale)
    cache = _SUBPROBLEMS.__dict__
    if key not in cache:
        cache[key] = Subproblem(key[0], settings.virtual_control_weight, (settings.t_f_min, settings.t_f_max),
                                settings.trust_radius_sigma_scale)
    return cache[key]


def straight_line_guess(problem):
    """Szmuk's initialization: states interpolated between the boundary conditions, hover thrust.

    Returns ``(trajectory (K, 17), t_f)``. Attitude is interpolated (then normalized) from q0
    to q_f, mass from m_wet to the mass after hovering for ``t_f_guess``.
    """
    K = problem.K
    s = np.linspace(0.0, 1.0, K)[:, None]
    x0 = problem.x0
    site = problem.landing_site if problem.landing_site is not None else _box_point(problem)
    X = (1 - s) * x0 + s * np.append(problem.final_state(site), 0.0)
    X[:, L.Q] /= np.linalg.norm(X[:, L.Q], axis=1, keepdims=True)
    g = float(np.linalg.norm(problem.g))
    hover = np.clip(problem.m_wet * g, problem.T_min, problem.T_max)
    m_end = max(problem.m_wet - problem.alpha_m * hover * problem.t_f_guess, problem.m_dry)
    X[:, L.M] = (1 - s[:, 0]) * problem.m_wet + s[:, 0] * m_end
    U = np.zeros((K, 3))
    U[:, 2] = np.clip(X[:, L.M] * g, problem.T_min, problem.T_max)
    return np.hstack([X, U]), problem.t_f_guess


def _box_point(problem):
    """The point of the landing box nearest to the initial horizontal position."""
    x_min, x_max, y_min, y_max = problem.landing_box
    return float(np.clip(problem.r0[0], x_min, x_max)), float(np.clip(problem.r0[1], y_min, y_max))


def estimate_t_f(trajectory):
    """Final time implied by a ``(K, 17)`` trajectory without one: least squares on
    ``r_{k+1} − r_k ≈ Δt (v_k + v_{k+1}) / 2``."""
    dr = np.diff(trajectory[:, L.R], axis=0)
    v_mean = 0.5 * (trajectory[1:, L.V] + trajectory[:-1, L.V])
    denom = float(np.sum(v_mean * v_mean))
    dt = float(np.sum(dr * v_mean)) / denom if denom > 1e-12 else 0.0
    return dt * (trajectory.shape[0] - 1)


def project_guess(problem, trajectory):
    """Impose the boundary conditions and thrust bounds on a guess (e.g. a diffusion sample)."""
    z = np.array(trajectory, dtype=float, copy=True)
    fixed = problem.constrained_initial_state
    z[0, fixed] = problem.x0[fixed]
    site = problem.landing_site
    if site is None:
        x_min, x_max, y_min, y_max = problem.landing_box
        site = (np.clip(z[-1, 0], x_min, x_max), np.clip(z[-1, 1], y_min, y_max))
    z[-1, :L.M] = problem.final_state(site)
    z[:, L.Q] /= np.maximum(np.linalg.norm(z[:, L.Q], axis=1, keepdims=True), 1e-9)
    z[-1, 14:16] = 0.0
    norms = np.linalg.norm(z[:, L.T], axis=1, keepdims=True)
    z[:, L.T] *= np.clip(norms, problem.T_min, problem.T_max) / np.maximum(norms, 1e-9)
    return z


def solve(problem, initial_guess=None, t_f_guess=None, settings=None, should_stop=None, **solver_options):
    """Solve ``problem`` by SCvx; ``initial_guess`` is a ``(K, 17)`` trajectory (physical units).

    Without a guess, :func:`straight_line_guess`. ``t_f_guess`` defaults to the value implied by
    the guess (:func:`estimate_t_f`), or ``problem.t_f_guess``. ``should_stop()`` (optional) is
    asked before every iteration; when it returns true the solve ends unconverged with reason
    ``"stopped"`` (a caller's deadline or cancel request).
    """
    settings = settings or ScvxSettings()
    start = time.perf_counter()
    dynamics = LanderDynamics(problem)
    sub = _subproblem(problem, settings)
    sub.set_problem(problem)
    if initial_guess is None:
        guess, sigma = straight_line_guess(problem)
    else:
        guess = np.asarray(initial_guess, dtype=float)
        if guess.shape != (problem.K, L.CHANNELS) or not np.all(np.isfinite(guess)):
            raise ValueError(f"initial_guess must be a finite ({problem.K}, {L.CHANNELS}) array, got {guess.shape}")
        guess = project_guess(problem, guess)
        sigma = estimate_t_f(guess)
    if t_f_guess is not None:
        sigma = float(t_f_guess)
    if not settings.t_f_min <= sigma <= settings.t_f_max:
        sigma = problem.t_f_guess
    X, U = guess[:, :L.STATE_DIM], guess[:, L.STATE_DIM:]

    w_nu = settings.virtual_control_weight
    if problem.objective == "time":
        phi = progress = lambda X, sigma: sigma  # noqa: E731
    else:
        progress = lambda X, sigma: X[0, L.M] - X[-1, L.M]  # noqa: E731 (fuel burnt)
        phi = lambda X, sigma: progress(X, sigma) / problem.alpha_m  # noqa: E731 (∫‖T‖dt)
    t_disc = t_solve = 0.0

    def linearize(X, U, sigma):
        nonlocal t_disc
        t0 = time.perf_counter()
        disc = discretize(dynamics, X, U, sigma, settings.rk4_substeps)
        t_disc += time.perf_counter() - t0
        defects = X[1:] - disc.x_next
        return disc, defects, phi(X, sigma) + w_nu * float(np.abs(defects).sum())

    disc, defects, J_ref = linearize(X, U, sigma)
    eta, w_delta = settings.trust_radius, settings.trust_penalty
    history, converged, reason = [], False, "iteration limit reached"
    iteration = 0
    for iteration in range(1, settings.max_iterations + 1):
        if should_stop is not None and should_stop():
            reason = "stopped"
            break
        sub.set_reference(X, U, sigma, disc, eta, w_delta)
        t0 = time.perf_counter()
        result = sub.solve(**solver_options)
        t_solve += time.perf_counter() - t0
        if result.X is None:
            history.append({"iteration": iteration, "status": result.status, "trust_radius": eta})
            if result.status.startswith("infeasible") and eta < settings.trust_radius_max:
                eta = min(eta * settings.grow, settings.trust_radius_max)  # guess too far from feasible
                continue
            reason = f"convex sub-problem {result.status}"
            break
        disc_c, defects_c, J_c = linearize(result.X, result.U, result.sigma)
        step = max(float(np.max(np.linalg.norm(np.hstack([result.X - X, result.U - U]), axis=1))),
                   abs(result.sigma - sigma))
        defect = float(np.abs(defects_c).max())
        predicted, actual = J_ref - result.linear_cost, J_ref - J_c
        rho = actual / predicted if predicted > 0 and settings.ratio_test else 1.0
        record = {"iteration": iteration, "cost": J_c, "t_f": result.sigma, "trust_radius": eta,
                  "virtual_control": float(np.abs(result.nu).sum()), "defect": defect, "step": step,
                  "rho": rho, "status": result.status}
        history.append(record)
        before, after = progress(X, sigma), progress(result.X, result.sigma)
        stalled = step <= settings.tol_step or abs(after - before) <= settings.tol_cost * abs(before)
        record["accepted"] = rho >= settings.rho0 or (stalled and defect <= settings.tol_defect)
        if record["accepted"]:
            X, U, sigma, disc, J_ref = result.X, result.U, result.sigma, disc_c, J_c
        if stalled and defect <= settings.tol_defect:
            converged, reason = True, "converged"
            break
        if step <= settings.tol_step:
            # Stationary: a small remaining defect is accepted (a nearly active constraint can keep
            # the L1 penalty from zeroing it); a large one means the problem is locally infeasible.
            converged = defect <= settings.tol_infeasible
            reason = "converged" if converged else (
                f"infeasible: virtual control {record['virtual_control']:.3g} did not vanish")
            break
        if stalled:
            w_delta = min(w_delta * settings.polish_factor, MAX_TRUST_PENALTY)  # shorter steps
        if rho < settings.rho1:
            eta = min(eta, step) / settings.shrink
        elif rho >= settings.rho2:
            eta = min(eta * settings.grow, settings.trust_radius_max)
        if eta < settings.trust_radius_min:
            reason = "trust region collapsed"
            break
    return Solution(converged=converged, reason=reason, iterations=iteration, t_f=float(sigma),
                    trajectory=np.hstack([X, U]), history=history, time_discretize_s=t_disc,
                    time_solve_s=t_solve, solve_time_s=time.perf_counter() - start)
