"""``difftraj evaluate paper``: the paper's experiments in one seeded run, one report.

Each experiment calls the existing study at the paper's settings (``FULL``) or at tiny ones
(``QUICK``, run by the test suite so that the command cannot rot) and is reduced to rows of one
table, *paper figure | paper value | ours | command | commit*. Written under ``OUT/paper``:
``report.json`` (every study's full report), ``report.md`` (the table) and each study's figures
in a folder named after it.

The training and held-out datasets (``data/train``, ``data/heldout``) are not bundled; the
experiments that need them (the distribution statistics against held-out optimizer trajectories,
the warm-start table with its regression baseline) are skipped with a line saying so when their
folder is absent. Everything else runs on the bundled model.
"""

import json
import subprocess
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from tqdm import tqdm

from difftraj_ros.studies import composition_evaluation as ce
from difftraj_ros.studies import figures
from difftraj_ros.studies.evaluation import record_energies
from difftraj_ros.studies.reporting import json_safe

# The paper's numbers (paper.tex; the timing figures as quoted in issue 21).
PAPER = {"glideslope": "4.5 % of 950 segments composed vs ~10 % plain (30°, 50 trajectories)",
         "risk": "< 7 % composed vs 11 % plain land where risk > 10 %",
         "inpainting": "waypoints met exactly; samples pass both sides",
         "energy": "negative energy rises from the Gaussian draw to the sample",
         "distribution": "samples match the optimizer's per-channel distributions",
         "warmstart": "diffusion warm starts speed SCvx up",
         "sampling": "1,000 samples in 70 s",
         "optimizer": "100 optimizer solves in 340 s",
         "homotopy": "DNN crosses the obstacle in 42 %, diffusion in 2 %"}


HELD_OUT, TRAIN = "data/heldout", "data/train"     # relative to the working directory


@dataclass(frozen=True)
class Settings:
    """Sizes of one run: samples per study, risk maps, SCvx solves, homotopy seeds and data."""

    glideslope_n: int = 50
    risk_maps: int = 20
    risk_n: int = 50
    inpainting_n: int = 100
    energy_n: int = 100
    distribution_n: int = 1000
    warmstart_n: int = 100
    regression_steps: int = 3000     # the warm-start table's regression baseline
    sampling_n: int = 1000
    solves: int = 100
    steps: int = None            # DDIM steps (None: the sampler's default, 20)
    homotopy: tuple = (("workers", 2),)   # keyword overrides of evaluate_homotopy, as (key, value) pairs
    progress: bool = True        # the long studies' own progress (warm-start problems, homotopy seeds)


FULL = Settings()
QUICK = Settings(glideslope_n=2, risk_maps=1, risk_n=2, inpainting_n=2, energy_n=2, distribution_n=2, warmstart_n=1,
                 regression_steps=3, sampling_n=2, solves=1, steps=2,
                 homotopy=(("seeds", (0,)), ("n_train", 8), ("n_test", 2), ("n_boundary", 2), ("dnn_steps", 3),
                           ("diffusion_train_steps", 3), ("diffusion_steps", 10), ("figure_samples", 4)))


def commit():
    """``git describe --always --dirty`` of this checkout, or ``"unknown"`` outside a git work tree."""
    try:
        out = subprocess.run(["git", "describe", "--always", "--dirty"], capture_output=True, text=True, timeout=10,
                             cwd=Path(__file__).parent)
    except OSError:
        return "unknown"
    return out.stdout.strip() or "unknown"


def _pct(share):
    return "–" if share is None else f"{100 * share:.1f} %"


def glideslope(pipeline, s, seed, out):
    r = ce.evaluate_glideslope(pipeline, n=s.glideslope_n, seed=seed, steps=s.steps, out_dir=out)
    ours = (f"{_pct(r['composed']['segment_share'])} of {r['composed']['segments']} segments composed vs "
            f"{_pct(r['plain']['segment_share'])} plain")
    return r, [("glideslope negation (30°)", PAPER["glideslope"], ours,
                f"difftraj evaluate glideslope --n {s.glideslope_n} --seed {seed}")]


def risk(pipeline, s, seed, out):
    r = ce.evaluate_risk(pipeline, maps=s.risk_maps, n_per_map=s.risk_n, seed=seed, steps=s.steps, out_dir=out)
    ours = (f"{_pct(r['composed']['high_risk_share'])} composed vs {_pct(r['plain']['high_risk_share'])} plain "
            f"({s.risk_maps} maps × {s.risk_n})")
    return r, [("landing-risk maps, Algorithm 1", PAPER["risk"], ours,
                f"difftraj evaluate risk --maps {s.risk_maps} --n {s.risk_n} --seed {seed}")]


def inpainting(pipeline, s, seed, out):
    r = ce.evaluate_inpainting(pipeline, n=s.inpainting_n, seed=seed, steps=s.steps, out_dir=out)
    split = r["split"]
    ours = f"max error {r['max_error']:.1e}; {split['left']} pass left, {split['right']} right"
    return r, [("inpainting (initial state + waypoint)", PAPER["inpainting"], ours,
                f"difftraj evaluate inpainting --n {s.inpainting_n} --seed {seed}")]


def energy(pipeline, s, seed, out):
    records = record_energies(pipeline, n=s.energy_n, seed=seed, steps=s.steps)
    out.mkdir(parents=True, exist_ok=True)
    path = figures.plot_negative_energy(records, out / "negative_energy.png")
    means = {rec.role: float(np.mean(rec.node_negative_energy)) for rec in records}
    r = {"n": s.energy_n, "mean_negative_energy_per_point": means, "figures": [Path(path).name]}
    ours = ", ".join(f"{role} {value:.2f}" for role, value in means.items())
    return r, [("Fig. 10 negative energy (noise, middle, sample)", PAPER["energy"], ours,
                f"difftraj evaluate distribution --n {s.energy_n} --seed {seed} (energy figure)")]


def distribution(pipeline, s, seed, out, reference=HELD_OUT):
    from difftraj_ros.data import dataset
    from difftraj_ros.data.conditions import training_pairs
    from difftraj_ros.studies.evaluation import evaluate_distribution
    held_out = dataset.load(reference)
    r = evaluate_distribution(pipeline, held_out["trajectories"], n=s.distribution_n, seed=seed, steps=s.steps,
                              out_dir=out, conditions=training_pairs(held_out)[0])
    passing = sum(bool(row["passes"]) for row in r["channels"] if row["passes"] is not None)
    ours = f"{passing} of {sum(row['passes'] is not None for row in r['channels'])} channels within the goals"
    return r, [("distribution figures (per channel)", PAPER["distribution"], ours,
                f"difftraj evaluate distribution --n {s.distribution_n} --seed {seed}")]


def warmstart(pipeline, s, seed, out, data=TRAIN):
    from difftraj_ros.data import dataset
    from difftraj_ros.data.conditions import training_pairs
    from difftraj_ros.studies.warm_start import evaluate_warmstart
    features, trajectories = training_pairs(dataset.load(data))
    r = evaluate_warmstart(pipeline, features, trajectories, n=s.warmstart_n, seed=seed + 2, steps=s.steps,
                           out_dir=out, progress=s.progress, regression_steps=s.regression_steps)
    methods = r["methods"]
    ours = "; ".join(f"{name}: {_pct(m['converged'])} converged, median {m['iterations_median']:.0f} iterations"
                     for name, m in methods.items())
    return r, [("warm-start table", PAPER["warmstart"], ours,
                f"difftraj evaluate warm-start --n {s.warmstart_n} --seed {seed + 2}")]


def timing(pipeline, s, seed, out):
    from difftraj_ros.composition.composed import ComposedSampler
    from difftraj_ros.scvx.solver import ScvxSettings
    from difftraj_ros.studies.scvx_timing import cold_solves
    from difftraj_ros.vehicle.distribution import ProblemDistribution
    sampler = ComposedSampler(pipeline)
    sampler.sample(1, steps=s.steps, seed=seed)     # start-up not charged to the timed run
    start = time.perf_counter()
    sampler.sample(s.sampling_n, steps=s.steps, seed=seed)
    sampling_s = time.perf_counter() - start
    rows = cold_solves(s.solves, seed, ProblemDistribution(), ScvxSettings(), reference=False,
                       progress=s.progress)["rows"]
    converged = sum(bool(row["converged"]) for row in rows)
    r = {"device": str(pipeline.device), "sampling_n": s.sampling_n, "sampling_s": sampling_s,
         "solves": s.solves, "solve_s_total": float(np.sum([row["solve_time_s"] for row in rows])),
         "converged": converged}
    steps = s.steps or 20
    return r, [("sampling time", PAPER["sampling"], f"{s.sampling_n} samples in {sampling_s:.1f} s "
                f"(DDIM {steps}, {r['device']})", f"difftraj sample --n {s.sampling_n} --seed {seed}"),
               ("optimizer time", PAPER["optimizer"], f"{s.solves} cold SCvx solves in {r['solve_s_total']:.1f} s "
                f"({converged} converged)", f"difftraj bench scvx --n {s.solves} --seed {seed} --no-reference")]


def homotopy(pipeline, s, seed, out):
    from difftraj_ros.studies.homotopy import evaluate_homotopy
    r = evaluate_homotopy(out_dir=out, progress=s.progress, **dict(s.homotopy))
    rows = []
    for name, label in (("like_training", "starts like training"), ("boundary", "starts near the class boundary")):
        d, n = r["mean"][name]["diffusion"], r["mean"][name]["dnn"]
        ours = (f"DNN {_pct(n['crossing_share'])}, diffusion {_pct(d['crossing_share'])} cross; same class "
                f"{_pct(n['class_agreement'])} / {_pct(d['class_agreement'])} (mean of {len(r['seeds'])} seeds)")
        rows.append((f"Fig. 2 homotopy, {label}", PAPER["homotopy"], ours,
                     f"difftraj evaluate homotopy --seeds {len(r['seeds'])}"))
    return r, rows


EXPERIMENTS = (("glideslope", glideslope, None), ("risk", risk, None), ("inpainting", inpainting, None),
               ("energy", energy, None), ("distribution", distribution, HELD_OUT),
               ("warmstart", warmstart, TRAIN), ("timing", timing, None), ("homotopy", homotopy, None))


def evaluate_paper(pipeline, out_dir, settings=FULL, seed=0, progress=True, only=None):
    """Run every experiment (or those named in ``only``) and write ``out_dir/paper``; returns the report.

    An experiment whose dataset folder (``EXPERIMENTS``' third field) is absent is recorded as
    skipped with the reason, not run.
    """
    settings = replace(settings, progress=progress)
    out = Path(out_dir) / "paper"
    out.mkdir(parents=True, exist_ok=True)
    selected = [e for e in EXPERIMENTS if only is None or e[0] in only]
    report = {"commit": commit(), "seed": seed, "settings": repr(settings), "experiments": {}, "rows": [],
              "skipped": {}, "times_s": {}}
    for name, run, needs in tqdm(selected, desc="paper", unit="experiment", disable=not progress):
        if needs is not None and not Path(needs).exists():
            report["skipped"][name] = f"no dataset at {needs} (generate it with `difftraj dataset`)"
            continue
        start = time.perf_counter()
        result, rows = run(pipeline, settings, seed, out / name)
        report["times_s"][name] = time.perf_counter() - start
        report["experiments"][name] = result
        report["rows"] += [list(row) for row in rows]
    report = json_safe(report)
    (out / "report.json").write_text(json.dumps(report, indent=1, allow_nan=False))
    (out / "report.md").write_text(format_paper_table(report))
    return report


def format_paper_table(report):
    """The Markdown table *paper figure | paper value | ours | command | commit*, then the skipped lines."""
    lines = ["| paper figure | paper value | ours | command | commit |", "|---|---|---|---|---|"]
    for figure, paper, ours, command in report["rows"]:
        lines.append(f"| {figure} | {paper} | {ours} | `{command}` | {report['commit']} |")
    for name, reason in report["skipped"].items():
        lines.append(f"\nskipped {name}: {reason}")
    return "\n".join(lines) + "\n"
