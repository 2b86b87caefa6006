"""``difftraj evaluate keep-outs``: SCvx around a dome, from a straight line and from three starts.

The requests (issue 33): Table 2 states (thrust-to-weight at least :data:`CAPABLE_THRUST_TO_WEIGHT`),
each first solved with its landing site free (the default box); one dome on the ground (``z = 0``, equal
semi-axes, radius in :data:`RADIUS`) is centered on the horizontal path from the start to that
free-site optimum's touchdown at a share :data:`FRACTION` of the way, moved sideways by up to
:data:`SIDEWAYS` of its radius; the request lands at that touchdown with the dome as its keep-out
(a dome that would hold the touchdown, or lies within :data:`START_CLEARANCE` radii of the start
horizontally, is drawn again, up to :data:`REDRAWS` times). Descents from Table 2's
altitudes (1–4) pass high above such a dome; the ``tower`` shape stretches the same volume upwards to a
vertical semi-axis of twice the start's altitude, so that a descent has to pass it left or right (its
section at the start's altitude is still 0.87 of its radius wide); ``hill``, to R above the straight line at its
center (the line crosses it, a descent may pass over it).

Each request is solved by SCvx from the straight line and from the straight line bent left and right
of the dome (:func:`~difftraj_ros.scvx.detours.detour_guess`); "best of three" keeps the accepted solve
with the least ``t_f`` and costs the three solves' time. A request is *active* when its optimum without
the dome (SCvx from the straight line) flies through the dome. A solve is accepted when it converged, passes
the node checks and the touchdown propagation (:func:`~difftraj_ros.scvx.reference.feasible`) and its
densely propagated flight enters no volume (:func:`~difftraj_ros.vehicle.feasibility.keep_out_intrusion`).
"""

import time

import numpy as np

from difftraj_ros.core import layout as L
from difftraj_ros.scvx.detours import CLASSES, SIDES, detour_guess, lateral_direction, passage_class
from difftraj_ros.scvx.reference import CONSTRAINT_TOLERANCE, feasible
from difftraj_ros.scvx.solver import solve
from difftraj_ros.vehicle.distribution import problem_rng
from difftraj_ros.vehicle.feasibility import keep_out_intrusion
from difftraj_ros.vehicle.problem import KeepOut

CAPABLE_THRUST_TO_WEIGHT = 1.5
RADIUS = (0.5, 1.0)
FRACTION = (0.3, 0.7)
SIDEWAYS = 0.3
REDRAWS = 20
STARTS = ("straight", *SIDES)
SHAPES = ("dome", "hill", "tower")
START_CLEARANCE = 2.0   # radii: a start next to a volume with its initial velocity towards it cannot avoid it


def accepted(problem, solution):
    """Whether ``solution`` passes the checks of this module's docstring; ``(accepted, reason)``."""
    if not feasible(problem, solution):
        return False, solution.reason if not solution.converged else "fails the node or propagation checks"
    depth, when, index = keep_out_intrusion(problem, solution.trajectory, solution.t_f)
    if depth > CONSTRAINT_TOLERANCE:
        return False, f"the propagated flight enters keep-out {index} at t = {when:.3g} (depth {depth:.3g})"
    return True, "accepted"


def draw_dome(problem, touchdown, rng, shape="dome"):
    """A :class:`KeepOut` of ``shape`` (:data:`SHAPES`) between ``problem``'s start and ``touchdown (2,)``
    outside which both lie, or None."""
    start = np.asarray(problem.r0[:2])
    path = np.append(touchdown - start, 0.0)
    left = lateral_direction(problem, np.vstack([problem.r0, [*touchdown, 0.0]]))
    for _ in range(REDRAWS):
        radius, share = rng.uniform(*RADIUS), rng.uniform(*FRACTION)
        center = np.append(start, 0.0) + share * path + rng.uniform(-SIDEWAYS, SIDEWAYS) * radius * left
        height = {"dome": radius, "hill": radius + (1.0 - share) * problem.r0[2], "tower": 2.0 * problem.r0[2]}[shape]
        dome = KeepOut(tuple(center), (radius, radius, height))
        clear = np.linalg.norm(start - center[:2]) >= START_CLEARANCE * radius
        if dome.level([*touchdown, 0.0]) > 1.0 and clear:
            return dome
    return None


def keep_out_requests(n, seed, distribution, settings, shape="dome"):
    """``n`` requests of the module docstring from stream ``seed``: a list of Problems."""
    requests, index = [], 0
    while len(requests) < n:
        rng = problem_rng(seed, index)
        index += 1
        problem = distribution.sample(rng)
        if problem.thrust_to_weight < CAPABLE_THRUST_TO_WEIGHT:
            continue
        free = solve(problem.replace(landing_site=None), settings=settings)
        if not free.converged:
            continue
        touchdown = free.trajectory[-1, L.R_XY]
        dome = draw_dome(problem, touchdown, rng, shape)
        if dome is not None:
            requests.append(problem.replace(landing_site=tuple(touchdown), keep_outs=(dome,)))
    return requests


def solve_from(problem, start, settings):
    """One row: SCvx on ``problem`` from ``start`` (one of :data:`STARTS`), its verdict, t_f, time and class."""
    volume = problem.keep_outs[0]
    guess = None if start == "straight" else detour_guess(problem, volume, start)
    solution = solve(problem, initial_guess=None if guess is None else guess[0],
                     t_f_guess=None if guess is None else guess[1], settings=settings)
    ok, reason = accepted(problem, solution)
    return {"start": start, "accepted": ok, "reason": reason, "t_f": solution.t_f if ok else None,
            "iterations": solution.iterations, "time_s": solution.solve_time_s,
            "class": passage_class(problem, volume, solution.trajectory) if ok else None}


def evaluate_keep_outs(n, seed, distribution, settings, shape="dome"):
    """Rows per request: the dome, each start's solve, and the best of three; see :func:`format_report`."""
    started = time.perf_counter()
    rows = []
    for problem in keep_out_requests(n, seed, distribution, settings, shape):
        volume = problem.keep_outs[0]
        runs = {start: solve_from(problem, start, settings) for start in STARTS}
        unconstrained = solve(problem.replace(keep_outs=()), settings=settings)
        good = [run for run in runs.values() if run["accepted"]]
        best = min(good, key=lambda run: run["t_f"]) if good else None
        rows.append({"dome": volume.to_dict(), "landing_site": list(problem.landing_site), "runs": runs,
                     "best": {"accepted": best is not None, "t_f": best["t_f"] if best else None,
                              "start": best["start"] if best else None,
                              "time_s": sum(run["time_s"] for run in runs.values())},
                     "classes": sorted({run["class"] for run in good}),
                     "active": keep_out_intrusion(problem, unconstrained.trajectory, unconstrained.t_f)[0] > 0})
    return {"n": n, "seed": seed, "shape": shape, "rows": rows, "wall_s": time.perf_counter() - started}


def _median(values):
    values = [v for v in values if v is not None]
    return float(np.median(values)) if values else float("nan")


def format_report(report):
    """The table: acceptance, median t_f (over requests both accept), p50/p90 time for each method."""
    rows = report["rows"]
    straight = [row["runs"]["straight"] for row in rows]
    best = [row["best"] for row in rows]
    both = [i for i, row in enumerate(rows) if straight[i]["accepted"] and best[i]["accepted"]]
    lines = [f"{len(rows)} requests (seed {report['seed']}), one {report['shape']} each; {report['wall_s']:.1f} s in all",
             f"{'method':<22}{'accepted':>10}{'median t_f':>12}{'p50 s':>8}{'p90 s':>8}"]
    for name, runs in (("straight line", straight), ("best of three starts", best)):
        times = [run["time_s"] for run in runs]
        lines.append(f"{name:<22}{sum(r['accepted'] for r in runs):>6}/{len(runs):<3}"
                     f"{_median([runs[i]['t_f'] for i in both]):>12.4f}"
                     f"{np.percentile(times, 50):>8.3f}{np.percentile(times, 90):>8.3f}")
    ratios = [straight[i]["t_f"] / best[i]["t_f"] for i in both]
    lines.append(f"t_f straight / best: median {_median(ratios):.4f}, max {max(ratios, default=float('nan')):.4f} "
                 f"over {len(both)} requests both accept")
    counts = {c: sum(c in row["classes"] for row in rows) for c in CLASSES}
    lines.append(f"requests whose optimum without the dome enters it: {sum(row['active'] for row in rows)}")
    lines.append("requests with an accepted plan passing " + ", ".join(f"{c}: {k}" for c, k in counts.items())
                 + f"; with two classes or more: {sum(len(row['classes']) > 1 for row in rows)}")
    reasons = {}
    for run in straight + [r for row in rows for s, r in row["runs"].items() if s != "straight"]:
        if not run["accepted"]:
            reasons[run["reason"][:60]] = reasons.get(run["reason"][:60], 0) + 1
    lines += [f"  refused ({k}x): {reason}" for reason, k in sorted(reasons.items(), key=lambda kv: -kv[1])]
    return "\n".join(lines)
