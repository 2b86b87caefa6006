"""The PythonRobotics ``rocket_powered_landing`` case (issue 12), our side of the side-by-side run.

The peer (AtsushiSakai/PythonRobotics, ``AerialNavigation/rocket_powered_landing``, after Szmuk &
Açıkmeşe 2018) solves one 6-DoF minimum-time landing with K = 50, drawn by its
``Rocket_Model_6DoF(np.random.default_rng(1234))``; ``config/pythonrobotics_case.json`` is that draw
as a :class:`~difftraj_ros.vehicle.problem.Problem`. Its constants are this package's defaults
(m_wet 3, m_dry 2.2, T 0.3…5, gimbal 20°, tilt 90°, ω_max 60°/s, J 0.01 I, r_T 0.01 behind the
centre of mass on the thrust axis, α_m 0.01, |g| 1, touchdown velocity 0.1 down, identity attitude
and zero rate at touchdown, no lateral thrust at the last node, free final mass), plus the
glideslope 20°, the free initial attitude and the peer's t_f guess 10.

Frames: the peer has x up (inertial and body: thrust along body +x); this package has z up. The
cyclic permutation ``(x, y, z)_peer → (z, x, y)_ours``, i.e. ``ours = (peer_y, peer_z, peer_x)``, is a
proper rotation, so it maps r, v, ω, the body thrust and the quaternion's vector part alike
(:func:`from_x_up`); both use Hamilton quaternions with
``q̇ = ½ Ω(ω) q`` and ``v̇ = C_I<-B(q) T / m + g``.

The peer itself is not part of this package: ``PEER_PUBLISHED`` quotes its numbers (the issue's,
and the side-by-side run of the README), and :func:`our_side` measures ours.
Run: ``python -m difftraj_ros.studies.peer_case [PROBLEM.json]``.
"""

import sys
import time
from pathlib import Path

import numpy as np

CASE = Path(__file__).resolve().parents[2] / "config" / "pythonrobotics_case.json"

# The peer's cvxpy + Clarabel loop on this case (its convergence test: trust-region norms < 1e-3 and
# ‖ν‖∞ < 1e-7; its w_Δ grows 1.5x per iteration). The issue's run, and the README's side-by-side run.
PEER_PUBLISHED = {"issue 12": {"t_f": 3.790, "iterations": 16, "wall_s": 5.6},
                  "side by side (README)": {"t_f": 3.7897, "iterations": 16, "wall_s": 5.87}}

X_UP_TO_Z_UP = (1, 2, 0)  # ours[i] = peer[X_UP_TO_Z_UP[i]]


def from_x_up(vector):
    """A 3-vector (or ``(..., 3)`` array) in the peer's x-up frame, in this package's z-up frame."""
    return np.asarray(vector, float)[..., list(X_UP_TO_Z_UP)]


def _row(name, problem, solution, wall_s):
    from difftraj_ros.scvx.reference import feasible
    return {"name": name, "t_f": solution.t_f, "iterations": solution.iterations, "wall_s": wall_s,
            "converged": solution.converged, "feasible": feasible(problem, solution), "reason": solution.reason}


def our_side(path=CASE):
    """Solve the case in this process: the default solve (first in the process, then warm) and the
    reference solve. Returns ``(problem, rows)``; ``wall_s`` is measured around each call."""
    from difftraj_ros.scvx.reference import reference_solve
    from difftraj_ros.scvx.solver import solve
    from difftraj_ros.vehicle.problem import Problem

    problem = Problem.from_json(path)
    rows = []
    for name in ("default, first solve", "default, warm"):
        start = time.perf_counter()
        solution = solve(problem)
        rows.append(_row(name, problem, solution, time.perf_counter() - start))
    start = time.perf_counter()
    solution = reference_solve(problem)
    rows.append(_row("reference_solve", problem, solution, time.perf_counter() - start))
    return problem, rows


def format_rows(rows, peer_wall_s=None):
    lines = [f"{'':24s} {'t_f':>8s} {'iter':>5s} {'wall s':>8s} {'conv':>5s} {'feas':>5s}"
             + ("  % of peer wall" if peer_wall_s else "")]
    for r in rows:
        share = f"  {100.0 * r['wall_s'] / peer_wall_s:6.1f} %" if peer_wall_s and r.get("feasible") is not None else ""
        feasible = "" if r.get("feasible") is None else str(r["feasible"])
        converged = "" if r.get("converged") is None else str(r["converged"])
        lines.append(f"{r['name']:24s} {r['t_f']:8.4f} {r['iterations']:5d} {r['wall_s']:8.3f} {converged:>5s} "
                     f"{feasible:>5s}{share}")
    return "\n".join(lines)


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    _, rows = our_side(argv[0] if argv else CASE)
    peer = PEER_PUBLISHED["side by side (README)"]
    print(format_rows([{"name": "peer (published)", **peer}, *rows], peer_wall_s=peer["wall_s"]))


if __name__ == "__main__":
    main()
