"""``difftraj evaluate warm-start``: does a diffusion warm start speed up SCvx?

On held-out Table 2 problems (landing site given), SCvx is solved from four initializations:

- ``cold``: Szmuk's straight line (``scvx.straight_line_guess``);
- ``diffusion``: one sample of the model conditioned on the problem (``planning.warm_start``) and
  inpainted to its initial state (node 0) and touchdown state (node K−1, all but the mass);
- ``best_of_n``: the best of N such samples by the lowest translational dynamics defect
  (``planning.warm_start.rank_samples``, the default of ``difftraj solve --warm-start diffusion``);
- ``best_of_n_energy``: the best of the same N samples by the lowest model energy Ê_θ(x, 0 | c);
- ``regression``: a feed-forward network trained on the same dataset to map the problem's
  parameters to its solution (``RegressionBaseline``, the mapping the paper argues against).

Reported per initialization: convergence rate, SCvx iterations, wall time per solve including
the time to produce the guess, final cost against the cold start's, and the speedup.
"""

import json
import time
from pathlib import Path

import numpy as np
import torch
from torch import nn
from tqdm import tqdm

from difftraj_ros.diffusion.conditioning import condition_vector
from difftraj_ros.diffusion.scaler import RobustScaler
from difftraj_ros.planning.warm_start import candidates, problem_condition, rank_samples
from difftraj_ros.scvx.solver import solve
from difftraj_ros.studies import figures
from difftraj_ros.studies.reporting import json_safe
from difftraj_ros.vehicle.distribution import ProblemDistribution, problem_rng

METHODS = ("cold", "diffusion", "best_of_n", "best_of_n_energy", "regression")
SAME_COST_TOL = 0.01


class RegressionBaseline(nn.Module):
    """MLP ``problem condition (20,) → trajectory (K, 17)`` (``conditioning.condition_vector``),
    trained with MSE in robust-scaled units."""

    def __init__(self, features, trajectories, hidden=256, seed=0):
        super().__init__()
        torch.manual_seed(seed)
        features, trajectories = np.asarray(features, float), np.asarray(trajectories, float)
        self.horizon, self.channels = trajectories.shape[1:]
        self.feature_mean, self.feature_std = features.mean(0), features.std(0) + 1e-9
        self.scaler = RobustScaler.fit(trajectories)
        self.net = nn.Sequential(nn.Linear(features.shape[1], hidden), nn.SiLU(), nn.Linear(hidden, hidden), nn.SiLU(),
                                 nn.Linear(hidden, self.horizon * self.channels))
        self.inputs = self._inputs(features)
        self.targets = torch.as_tensor(self.scaler.transform(trajectories), dtype=torch.float32).flatten(1)
        self.optimizer = torch.optim.Adam(self.net.parameters(), lr=1e-3)
        self.generator = torch.Generator().manual_seed(seed)

    def _inputs(self, features):
        return torch.as_tensor((np.asarray(features, float) - self.feature_mean) / self.feature_std,
                               dtype=torch.float32)

    def loss(self, index):
        return ((self.net(self.inputs[index]) - self.targets[index]) ** 2).mean()

    def train_step(self, batch_size=128):
        index = torch.randint(0, len(self.inputs), (batch_size,), generator=self.generator)
        loss = self.loss(index)
        self.optimizer.zero_grad()
        loss.backward()
        self.optimizer.step()
        return float(loss.detach())

    def fit(self, steps=3000, batch_size=128):
        for _ in range(steps):
            self.train_step(batch_size)
        return self

    def predict(self, problem):
        """``(K, 17)`` physical trajectory for one problem."""
        with torch.no_grad():
            out = self.net(self._inputs(condition_vector(problem)[None])).reshape(self.horizon, self.channels)
        return self.scaler.inverse_transform(out.double().numpy())


def held_out_problems(n, seed, min_thrust_to_weight=0.0):
    """The first ``n`` Table 2 draws of stream ``seed`` with at least this thrust-to-weight."""
    distribution, out, index = ProblemDistribution(), [], 0
    while len(out) < n:
        problem = distribution.sample(problem_rng(seed, index))
        index += 1
        if problem.thrust_to_weight >= min_thrust_to_weight:
            out.append(problem)
    return out


def _guesses(pipeline, regression, problem, samples, seed, steps=None):
    """``{method: (guess or None, seconds to make it)}`` for one problem."""
    out = {"cold": (None, 0.0)}
    start = time.perf_counter()
    out["diffusion"] = (candidates(pipeline, problem, 1, seed=seed, steps=steps)[0], time.perf_counter() - start)
    start = time.perf_counter()
    batch = candidates(pipeline, problem, samples, seed=seed + 1, steps=steps)
    sampled = time.perf_counter() - start
    condition = problem_condition(pipeline, problem)
    for method, criterion in (("best_of_n", "defect"), ("best_of_n_energy", "energy")):
        start = time.perf_counter()
        best = rank_samples(pipeline, batch, criterion, condition, problem.g)[0]
        out[method] = (batch[best], sampled + time.perf_counter() - start)
    start = time.perf_counter()
    out["regression"] = (regression.predict(problem), time.perf_counter() - start)
    return out


def evaluate_warmstart(pipeline, train_features, train_trajectories, n=200, seed=2, samples=8, out_dir=None,
                       min_thrust_to_weight=0.0, regression_steps=3000, progress=True, steps=None):
    """Solve ``n`` held-out problems from each initialization; returns a JSON-serializable report.
    ``steps``: DDIM steps per diffusion guess (None: the sampler's default)."""
    start = time.perf_counter()
    regression = RegressionBaseline(train_features, train_trajectories, seed=seed).fit(regression_steps)
    regression_train_s = time.perf_counter() - start
    rows = []
    for i, problem in enumerate(tqdm(held_out_problems(n, seed, min_thrust_to_weight), desc="warm start",
                                     disable=not progress)):
        for method, (guess, guess_s) in _guesses(pipeline, regression, problem, samples, 1000 * i, steps).items():
            solution = solve(problem, initial_guess=guess)
            rows.append({"problem": i, "method": method, "converged": bool(solution.converged),
                         "iterations": int(solution.iterations), "guess_s": guess_s,
                         "time_s": guess_s + solution.solve_time_s, "cost": float(solution.t_f)})
    report = {"n": n, "seed": seed, "samples": samples, "steps": steps, "regression_train_s": regression_train_s,
              "methods": {method: _method_summary(rows, method) for method in METHODS}, "rows": rows}
    report = json_safe(report)
    if out_dir is not None:
        out_dir = Path(out_dir)
        out_dir.mkdir(parents=True, exist_ok=True)
        report["figures"] = [Path(figures.plot_warmstart(rows, METHODS, out_dir / "warmstart.png")).name]
        (out_dir / "report.json").write_text(json.dumps(report, indent=1, allow_nan=False))
    return report


def _method_summary(rows, method):
    """Statistics of one initialization against the cold start on the same problems."""
    mine = {r["problem"]: r for r in rows if r["method"] == method}
    cold = {r["problem"]: r for r in rows if r["method"] == "cold"}
    iterations = np.array([r["iterations"] for r in mine.values()], float)
    times = np.array([r["time_s"] for r in mine.values()], float)
    both = [p for p in mine if mine[p]["converged"] and cold[p]["converged"]]
    ratio = np.array([mine[p]["cost"] / cold[p]["cost"] for p in both])
    speedup = np.array([cold[p]["time_s"] / mine[p]["time_s"] for p in both])
    iteration_ratio = np.array([cold[p]["iterations"] / max(mine[p]["iterations"], 1) for p in both])
    return {
        "converged": float(np.mean([r["converged"] for r in mine.values()])),
        "iterations_median": float(np.median(iterations)), "iterations_p90": float(np.percentile(iterations, 90)),
        "time_median_s": float(np.median(times)), "time_p90_s": float(np.percentile(times, 90)),
        "guess_median_s": float(np.median([r["guess_s"] for r in mine.values()])),
        "cost_same": float(np.mean(np.abs(ratio - 1) <= SAME_COST_TOL)) if both else None,
        "cost_better": float(np.mean(ratio < 1 - SAME_COST_TOL)) if both else None,
        "cost_worse": float(np.mean(ratio > 1 + SAME_COST_TOL)) if both else None,
        "cost_ratio_median": float(np.median(ratio)) if both else None,
        "speedup_median": float(np.median(speedup)) if both else None,
        "speedup_p10_p90": [float(np.percentile(speedup, 10)), float(np.percentile(speedup, 90))] if both else None,
        "iteration_ratio_median": float(np.median(iteration_ratio)) if both else None,
    }


def format_warmstart_report(report):
    lines = [f"warm start: {report['n']} held-out problems (seed {report['seed']}), best of {report['samples']} "
             f"samples; regression baseline trained in {report['regression_train_s']:.1f} s", "",
             f"{'method':<11} {'conv':>5} {'iter med/p90':>12} {'time med/p90 (s)':>17} {'guess (s)':>9} "
             f"{'cost vs cold: same/better/worse':>32} {'speedup med [p10, p90]':>24} {'cold/its':>8}"]
    for method, s in report["methods"].items():
        cost = ("–" if s["cost_same"] is None else
                f"{100 * s['cost_same']:.0f}/{100 * s['cost_better']:.0f}/{100 * s['cost_worse']:.0f} % "
                f"(×{s['cost_ratio_median']:.3f})")
        speed = "–" if s["speedup_median"] is None else \
            f"{s['speedup_median']:.2f} [{s['speedup_p10_p90'][0]:.2f}, {s['speedup_p10_p90'][1]:.2f}]"
        its = "–" if s["iteration_ratio_median"] is None else f"{s['iteration_ratio_median']:.2f}"
        lines.append(f"{method:<11} {100 * s['converged']:>4.0f}% "
                     f"{s['iterations_median']:>5.0f}/{s['iterations_p90']:<6.0f} "
                     f"{s['time_median_s']:>8.3f}/{s['time_p90_s']:<8.3f} {s['guess_median_s']:>9.3f} {cost:>32} "
                     f"{speed:>24} {its:>8}")
    return "\n".join(lines)


