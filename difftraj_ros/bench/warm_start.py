"""``difftraj bench warm-start``: the one-command warm start (numpy student) against the cold solve.

Two parts, both on one core (``OMP_NUM_THREADS=1`` is set for the subprocesses):

1. **Solves** on ``n`` problems — the held-out dataset's converged draws (``--data``, e.g.
   ``data/heldout``: Table 2, seed 1) or fresh Table 2 draws (stream ``seed``): each solved cold (Szmuk's straight
   line) and from :func:`~difftraj_ros.planning.warm_start.numpy_guess` with each of ``steps``
   (best of ``samples`` by defect), default SCvx settings as ``difftraj solve``. Per variant:
   convergence, iterations (median), ``guess_time_s + solve_time_s`` (median) against the cold
   ``solve_time_s``, and the t_f gap to the cold solve where both converged; ``+fallback`` is what
   ``difftraj solve`` does: a warm-started solve that does not converge is followed by the cold one
   (its iterations and time added, its result kept).
2. **Commands**: ``repeats`` runs each of ``difftraj solve PROBLEM`` and ``difftraj solve PROBLEM
   --warm-start diffusion`` in fresh interpreters, alternating, wall time per run (median).
"""

import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from difftraj_ros.vehicle.distribution import ProblemDistribution, problem_rng
from difftraj_ros.vehicle.problem import Problem

DEFAULT_PROBLEM = Path(__file__).resolve().parents[2] / "config" / "default_problem.json"


def problems(n, data=None, seed=5):
    """``n`` problems: the first ``n`` of the dataset at ``data`` (the draws its optimizer solved:
    ``dataset.load`` keeps the converged ones), else the first ``n`` Table 2 draws of stream ``seed``
    (every draw, also those no solver converges on)."""
    if data is None:
        return [ProblemDistribution().sample(problem_rng(seed, i)) for i in range(n)]
    from difftraj_ros.data import dataset

    params = dataset.load(data)["params"]
    if len(params) < n:
        raise ValueError(f"{data}: only {len(params)} problems for --n {n}")
    return [Problem.from_dict(p) for p in params[:n]]


def bench_solves(n=50, data=None, seed=5, steps=(2, 3, 5, 10), samples=8):
    """Part 1 (module docstring): ``{"rows": [{"cold": {...}, "steps_S": {...}}, ...]}``."""
    from difftraj_ros.diffusion.numpy_student import NumpyStudent
    from difftraj_ros.planning.warm_start import numpy_guess
    from difftraj_ros.scvx.solver import solve

    student = NumpyStudent.from_file()
    solve(Problem())   # the first solve of a process builds the sub-problem: not timed
    rows = []
    for problem in tqdm(problems(n, data, seed), desc="bench warm-start", unit="problem"):
        cold = solve(problem)
        row = {"cold": _figures(cold, 0.0)}
        for count in steps:
            guess, seconds = numpy_guess(student, problem, samples=samples, steps=count)
            row[f"steps_{count}"] = _figures(solve(problem, initial_guess=guess), seconds)
        rows.append(row)
    return {"n": n, "data": str(data) if data else None, "seed": seed, "steps": list(steps), "samples": samples,
            "rows": rows}


def _figures(solution, guess_time_s):
    return {"converged": solution.converged, "iterations": solution.iterations, "t_f": solution.t_f,
            "solve_time_s": solution.solve_time_s, "guess_time_s": guess_time_s}


def bench_commands(repeats=10, problem=DEFAULT_PROBLEM):
    """Part 2: ``{"cold": [wall s], "warm": [wall s]}`` of the two commands, alternating."""
    base = [sys.executable, "-m", "difftraj_ros.cli", "solve", str(problem)]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    walls = {"cold": [], "warm": []}
    for _ in range(repeats):
        for name, extra in (("cold", []), ("warm", ["--warm-start", "diffusion"])):
            start = time.perf_counter()
            subprocess.run(base + extra, check=True, capture_output=True, env=env)
            walls[name].append(time.perf_counter() - start)
    return walls


def summary(report):
    """Per variant: converged share, iterations median, time median, t_f gap (%) where both converged."""
    rows = report["rows"]
    cold_time = np.median([r["cold"]["solve_time_s"] for r in rows])
    out = {}
    for r in rows:
        for count in report["steps"]:
            warm, cold = r[f"steps_{count}"], r["cold"]
            r[f"steps_{count}+fallback"] = warm if warm["converged"] else {
                **cold, "iterations": warm["iterations"] + cold["iterations"], "guess_time_s": warm["guess_time_s"],
                "solve_time_s": warm["solve_time_s"] + cold["solve_time_s"]}
    for key in ["cold"] + [f"steps_{s}{tail}" for s in report["steps"] for tail in ("", "+fallback")]:
        picked = [r[key] for r in rows]
        both = [(r[key]["t_f"], r["cold"]["t_f"]) for r in rows if r[key]["converged"] and r["cold"]["converged"]]
        gaps = np.array([100.0 * (t / c - 1.0) for t, c in both] or [np.nan])
        total = np.array([p["guess_time_s"] + p["solve_time_s"] for p in picked])
        out[key] = {"converged": sum(p["converged"] for p in picked), "n": len(picked),
                    "iterations_median": float(np.median([p["iterations"] for p in picked])),
                    "guess_s_median": float(np.median([p["guess_time_s"] for p in picked])),
                    "guess_plus_solve_s_median": float(np.median(total)),
                    "cold_solve_s_median": float(cold_time),
                    "t_f_gap_pct_median": float(np.median(gaps)), "t_f_gap_pct_min": float(np.min(gaps)),
                    "t_f_gap_pct_max": float(np.max(gaps)),
                    "within_half_pct": int(np.sum(np.abs(gaps) <= 0.5)), "both_converged": len(both)}
    return out


def format_report(report, walls=None):
    s = summary(report)
    source = report["data"] or f"Table 2 stream {report['seed']}"
    lines = [f"warm start by the numpy student (best of {report['samples']} by defect), {report['n']} problems "
             f"of {source}",
             "  variant            converged | SCvx it. median | guess s | guess + solve s | t_f gap to cold % median "
             "[min, max] (|gap| <= 0.5 %)"]
    for key, v in s.items():
        lines.append(f"  {key:18s} {v['converged']:3d}/{v['n']:<3d}   | {v['iterations_median']:5.1f}           | "
                     f"{v['guess_s_median']:.3f}   | {v['guess_plus_solve_s_median']:.3f}           | "
                     f"{v['t_f_gap_pct_median']:+.4f} [{v['t_f_gap_pct_min']:+.3f}, {v['t_f_gap_pct_max']:+.3f}] "
                     f"({v['within_half_pct']}/{v['both_converged']})")
    if walls:
        cold, warm = np.median(walls["cold"]), np.median(walls["warm"])
        lines.append(f"  command wall (median of {len(walls['cold'])}): cold {cold:.3f} s, warm {warm:.3f} s, "
                     f"ratio {warm / cold:.2f}")
    return "\n".join(lines)
