"""``difftraj evaluate homotopy``: the paper's Fig. 2 argument, DNN regression vs. diffusion.

The problem, its convex programs and datasets are in ``homotopy_problem``; the two learned
planners in ``homotopy_models``. One run builds one dataset (train starts from ``data_seed``),
trains both models per training seed, and samples two test sets: starts drawn like the training
starts (``data_seed + 1``) and starts near the class boundary (``boundary_starts``, ``data_seed + 2``).
Reported per seed and averaged: the share of samples entering the true obstacle (crossing), the
share in the optimizer's homotopy class (class agreement) and the share passing left; for the
diffusion model one sample per start. ``samples_figure`` draws 200 diffusion samples for the
start nearest the boundary (two clusters expected) with the DNN's prediction and both optima.
Torch runs on one intra-op thread: the networks are tiny, and on a shared 2-core machine two
threads spin-waited a U-Net step from 25 ms to 2.5 s.
"""

import json
import multiprocessing
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict
from pathlib import Path

import numpy as np
import torch
from matplotlib.figure import Figure
from matplotlib.patches import Circle
from tqdm import tqdm

from difftraj_ros.studies.homotopy_models import sample_diffusion, train_diffusion, train_dnn
from difftraj_ros.studies.homotopy_problem import (
    CLASSES,
    PROBLEM,
    ClassProgram,
    boundary_starts,
    build_dataset,
    crosses_obstacle,
    homotopy_labels,
    penetration,
    sample_starts,
)

METHODS = ("optimizer", "dnn", "diffusion")
TEST_SETS = ("like_training", "boundary")
SEEDS = (0, 1, 2, 3, 4)
BOUNDARY_POOL = 20      # boundary test starts: the closest-cost 1 / BOUNDARY_POOL of the draws


def trajectory_metrics(trajectories, optimal_labels, problem=PROBLEM):
    """Crossing share, class agreement with the optimizer, left share and the median penetration
    (``penetration``, negative: clearance) of (M, K, 6) trajectories."""
    positions = trajectories[..., :2]
    labels = homotopy_labels(positions, problem)
    return {"crossing_share": float(crosses_obstacle(positions, problem).mean()),
            "class_agreement": float((labels == optimal_labels).mean()),
            "left_share": float((labels == 0).mean()),
            "median_penetration": float(np.median(penetration(positions, problem)))}


def plot_homotopy(panels, path, problem=PROBLEM):
    """Fig. 2 style: one panel per ``(title, trajectories (M, K, 6))``; crossing paths red. Returns ``path``."""
    fig = Figure(figsize=(4.2 * len(panels), 4.2))
    colors = {0: "tab:blue", 1: "tab:orange"}
    for i, (title, trajectories) in enumerate(panels):
        ax = fig.add_subplot(1, len(panels), i + 1)
        positions = trajectories[..., :2]
        crossing = crosses_obstacle(positions, problem)
        labels = homotopy_labels(positions, problem)
        for pos, cross, label in zip(positions, crossing, labels):
            ax.plot(pos[:, 0], pos[:, 1], color="tab:red" if cross else colors[int(label)],
                    lw=1.2 if cross else 0.7, alpha=0.9 if cross else 0.5, zorder=3 if cross else 2)
        _draw_obstacle(ax, problem)
        ax.set_title(f"{title}: {100 * crossing.mean():.0f} % cross")
    fig.suptitle("2-D homotopy example (blue: left, orange: right, red: crosses the obstacle)")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    return path


def _draw_obstacle(ax, problem):
    ax.add_patch(Circle(problem.center, problem.radius, color="grey", alpha=0.6, zorder=1))
    ax.add_patch(Circle(problem.center, problem.radius + problem.margin, fill=False, ls=":", color="grey"))
    ax.plot([0], [0], "k^", ms=7)
    ax.set_aspect("equal")
    ax.set_xlabel("x")
    ax.set_ylabel("z")
    ax.set_xlim(-3.2, 3.2)
    ax.set_ylim(-0.3, 4.4)


def samples_figure(samples, dnn, optima, start, path, problem=PROBLEM):
    """Diffusion samples ``(M, K, 6)`` for one ``start`` (4,), the DNN's prediction ``(K, 6)`` and the
    two class optima ``(2, K, 6)``; returns ``path``."""
    fig = Figure(figsize=(5.0, 4.2))
    ax = fig.add_subplot(1, 1, 1)
    positions = samples[..., :2]
    labels, crossing = homotopy_labels(positions, problem), crosses_obstacle(positions, problem)
    for pos, label, cross in zip(positions, labels, crossing):
        ax.plot(pos[:, 0], pos[:, 1], color="tab:red" if cross else ("tab:blue", "tab:orange")[int(label)],
                lw=0.5, alpha=0.35)
    for optimum in optima:
        ax.plot(optimum[:, 0], optimum[:, 1], "k--", lw=1.2)
    ax.plot(dnn[:, 0], dnn[:, 1], color="tab:purple", lw=2.0, label="DNN")
    _draw_obstacle(ax, problem)
    ax.set_title(f"{len(samples)} samples from ({start[0]:.2f}, {start[1]:.2f}): left "
                 f"{100 * (labels == 0).mean():.0f} %, cross {100 * crossing.mean():.0f} %", fontsize=9)
    ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    return path


def evaluate_homotopy(seeds=SEEDS, n_train=2000, n_test=200, n_boundary=100, data_seed=0, out_dir=None,
                      progress=True, dnn_steps=3000, diffusion_train_steps=6000, diffusion_steps=100,
                      sampler="ddpm", sampling_steps=None, figure_samples=200, workers=1):
    """Dataset, both models per training seed, both test sets; returns a JSON-serializable report.

    ``workers`` > 1 trains the seeds in that many processes (each on one torch thread; the results
    are the same as with one). With ``out_dir`` writes ``homotopy.json``, ``homotopy.png``
    (like-training starts, first seed) and ``homotopy_samples.png`` (``samples_figure``, first seed) there.
    """
    settings = dict(seeds=list(seeds), n_train=n_train, n_test=n_test, n_boundary=n_boundary, data_seed=data_seed,
                    dnn_steps=dnn_steps, diffusion_train_steps=diffusion_train_steps,
                    diffusion_steps=diffusion_steps, sampler=sampler, sampling_steps=sampling_steps)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        return _evaluate(settings, out_dir, progress, figure_samples, workers)
    finally:
        torch.set_num_threads(threads)


def _datasets(settings, log):
    """``{"train" | test set: (starts, trajectories, labels)}`` of one run."""
    clock, program, seed = time.perf_counter(), ClassProgram(PROBLEM), settings["data_seed"]
    sets = {}
    for name, count, rng_seed in (("train", settings["n_train"], seed),
                                  ("like_training", settings["n_test"], seed + 1)):
        starts = sample_starts(count, np.random.default_rng(rng_seed))
        sets[name] = (starts, *build_dataset(starts, program=program)[:2])
    sets["boundary"] = boundary_starts(settings["n_boundary"], np.random.default_rng(seed + 2), program=program,
                                       pool=BOUNDARY_POOL)[:3]
    log(f"dataset: {settings['n_train']} train, {settings['n_test']} + {settings['n_boundary']} test starts, "
        f"{time.perf_counter() - clock:.1f} s")
    return sets


def _run_seed(seed, settings, sets, figure_samples):
    """Train both models with training ``seed`` and sample the test sets: ``(row, shown, figure)``;
    ``shown``: the like-training outputs per method, ``figure``: ``(samples, dnn)`` for the boundary
    figure's start (both only when ``figure_samples`` > 0). Runs in a worker process too."""
    torch.set_num_threads(1)
    train_starts, train_traj, _ = sets["train"]
    clock = time.perf_counter()
    predict = train_dnn(train_starts, train_traj, settings["dnn_steps"], seed=seed)
    dnn_s = time.perf_counter() - clock
    clock = time.perf_counter()
    model = train_diffusion(train_traj, train_starts, settings["diffusion_train_steps"],
                            settings["diffusion_steps"], seed=seed)
    row = {"seed": seed, "dnn_train_s": dnn_s, "diffusion_train_s": time.perf_counter() - clock}
    outputs = {}
    for name in TEST_SETS:
        starts, optimal, labels = sets[name]
        clock = time.perf_counter()
        samples = sample_diffusion(model, starts, seed=seed, sampler=settings["sampler"],
                                   sampling_steps=settings["sampling_steps"])
        row[f"{name}_sample_s"] = time.perf_counter() - clock
        outputs[name] = {"optimizer": optimal, "dnn": predict(starts), "diffusion": samples}
        row[name] = {method: trajectory_metrics(traj, labels) for method, traj in outputs[name].items()}
    if figure_samples <= 0:
        return row, None, None
    start = sets["boundary"][0][0]
    figure = (sample_diffusion(model, np.repeat(start[None], figure_samples, axis=0), seed=settings["data_seed"],
                               sampler=settings["sampler"], sampling_steps=settings["sampling_steps"]),
              predict(start[None])[0])
    return row, outputs["like_training"], figure


def _describe(row):
    return (f"seed {row['seed']}: DNN {row['dnn_train_s']:.0f} s, diffusion {row['diffusion_train_s']:.0f} s to "
            "train; " + "; ".join(f"{name} {method} crossing {100 * row[name][method]['crossing_share']:.1f} %, "
                                  f"same class {100 * row[name][method]['class_agreement']:.1f} %"
                                  for name in TEST_SETS for method in ("dnn", "diffusion")))


def _evaluate(settings, out_dir, progress, figure_samples, workers):
    """``evaluate_homotopy`` body; ``settings`` its keyword values."""
    def log(message):
        if progress:
            tqdm.write(message)

    sets = _datasets(settings, log)
    seeds = settings["seeds"]
    figures = [figure_samples if (out_dir is not None and i == 0) else 0 for i in range(len(seeds))]
    bar = tqdm(total=len(seeds), desc="homotopy", unit="training seed", disable=not progress, leave=False)
    if workers > 1:
        # spawn: a forked child would inherit torch's thread pools in whatever state the parent left them
        with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn")) as pool:
            futures = [pool.submit(_run_seed, seed, settings, sets, n) for seed, n in zip(seeds, figures)]
            for future in as_completed(futures):
                log(_describe(future.result()[0]))
                bar.update()
            results = [future.result() for future in futures]
    else:
        results = []
        for seed, n in zip(seeds, figures):
            results.append(_run_seed(seed, settings, sets, n))
            log(_describe(results[-1][0]))
            bar.update()
    bar.close()
    per_seed = [row for row, _, _ in results]
    report = {"problem": {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(PROBLEM).items()},
              **settings, "workers": workers, "train_left_share": float((sets["train"][2] == 0).mean()),
              "per_seed": per_seed, "mean": _means(per_seed), "figures": []}
    if out_dir is not None:
        out_dir = Path(out_dir)
        out_dir.mkdir(parents=True, exist_ok=True)
        _, shown, (samples, dnn) = results[0]
        start = sets["boundary"][0][0]
        program = ClassProgram(PROBLEM)
        optima = np.array([program.solve(start, side)[0] for side in CLASSES])
        paths = [plot_homotopy([(m, shown[m]) for m in METHODS], out_dir / "homotopy.png"),
                 samples_figure(samples, dnn, optima, start, out_dir / "homotopy_samples.png")]
        report["figures"] = [Path(p).name for p in paths]
        (out_dir / "homotopy.json").write_text(json.dumps(report, indent=1))
    return report


def _means(per_seed):
    """``{test set: {method: {metric: mean over seeds}}}`` plus the worst seed's diffusion crossing."""
    out = {}
    for name in TEST_SETS:
        out[name] = {m: {k: float(np.mean([row[name][m][k] for row in per_seed])) for k in per_seed[0][name][m]}
                     for m in METHODS}
        out[name]["diffusion"]["worst_seed_crossing_share"] = max(row[name]["diffusion"]["crossing_share"]
                                                                  for row in per_seed)
    return out


def format_homotopy_report(report):
    """The report as a text table: crossing share and class agreement per method, test set and seed."""
    lines = [f"2-D homotopy example: {report['n_train']} train starts (seed {report['data_seed']}), "
             f"{report['n_test']} like-training and {report['n_boundary']} boundary test starts, margin "
             f"{report['problem']['margin']}, training seeds {report['seeds']}, diffusion {report['sampler']}",
             f"{'test set':<14} {'seed':>5} {'method':<10} {'crosses obstacle':>17} {'same class as optimum':>22}"]
    rows = [(str(row["seed"]), row) for row in report["per_seed"]] + [("mean", report["mean"])]
    for name in TEST_SETS:
        for seed, row in rows:
            for method in METHODS:
                m = row[name][method]
                lines.append(f"{name:<14} {seed:>5} {method:<10} {100 * m['crossing_share']:>16.1f}% "
                             f"{100 * m['class_agreement']:>21.1f}%")
    if report["figures"]:
        lines.append(f"figures: {', '.join(report['figures'])}")
    return "\n".join(lines)
