"""``difftraj evaluate distribution``: diffusion samples against optimizer trajectories.

All trajectories are ``(N, K, 17)`` arrays in the physical (non-dimensional) layout of
:mod:`difftraj_ros.core.layout`. Distribution differences are measured per channel in units of the
training set's pooled IQR per channel (``scaler.unit``; the network's unit when it is scaled per
channel), so one threshold fits every channel:

- channel statistics: the worst node's ``|mean_samples − mean_reference| / IQR`` and the range
  over nodes of ``std_samples / std_reference``. Goal: ``≤ 0.1`` and ``[0.75, 1.33]``.
- physical consistency of single trajectories: the dynamics defect, the quaternion-norm error
  and whether the mass never increases. The reference trajectories are evaluated the same way
  as a baseline.
- the model's per-point negative energy at the start, middle and end of the reverse process
  (the paper's negative-energy figure).

Plots live in :mod:`difftraj_ros.studies.figures`; nothing here needs ROS.
"""

import json
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from difftraj_ros.composition.composed import ComposedSampler
from difftraj_ros.core import layout as L
from difftraj_ros.planning.inpainting import boundary_inpainting
from difftraj_ros.scvx.discretization import discretize
from difftraj_ros.scvx.solver import estimate_t_f
from difftraj_ros.studies import figures
from difftraj_ros.studies.reporting import format_number, json_safe
from difftraj_ros.vehicle.dynamics import LanderDynamics
from difftraj_ros.vehicle.problem import Problem

MEAN_DIFF_GOAL_IQR = 0.1
STD_RATIO_GOAL = (0.75, 1.33)
# A node whose reference spread is below this fraction of the IQR is pinned (boundary
# conditions fix it); a std ratio there is noise over ~0, so it is skipped.
NEGLIGIBLE_STD_IQR = 1e-3
# The scaler's unit for a channel whose IQR vanishes (scaler.RobustScaler.fit).
FALLBACK_SCALE = 1.0
# Mass may rise by at most this much (non-dimensional) per interval and still count as
# non-increasing: far above the optimizer's tolerance (~1e-7), below the mass burnt in one
# interval at minimum thrust (α_m T_min Δt ≈ 8e-4 for Problem()'s vehicle and t_f ≈ 5).
MASS_INCREASE_TOL = 1e-4
ENERGY_SAMPLES = 100


def channel_statistics(samples, reference, scale):
    """Per-channel comparison of two trajectory sets, one JSON-serializable row per channel.

    ``samples (Ns, K, C)``, ``reference (Nr, K, C)`` physical; ``scale (C,)`` the IQR per channel.
    Each row: ``channel``, ``index``, ``scale``, ``mean_diff_iqr`` (worst node's
    ``|Δmean| / scale``) and ``worst_node``; ``std_ratio_min`` / ``std_ratio_max`` (and their
    nodes) over the nodes where the reference spreads (None if it spreads nowhere);
    ``pinned_nodes``: how many nodes were skipped; ``degenerate``: the scale is the fallback 1.0
    and the reference never spreads (e.g. ω_z ≡ 0), reported but not judged; ``passes_mean``,
    ``passes_std`` (None without a std ratio) and ``passes`` (None for a degenerate channel).
    """
    samples, reference = np.asarray(samples, float), np.asarray(reference, float)
    scale = np.asarray(scale, float)
    mean_diff = np.abs(samples.mean(axis=0) - reference.mean(axis=0)) / scale
    std_s, std_r = samples.std(axis=0), reference.std(axis=0)
    spreads = std_r >= NEGLIGIBLE_STD_IQR * scale
    ratio = std_s / np.where(spreads, std_r, 1.0)
    return [_channel_row(c, scale[c], mean_diff[:, c], ratio[:, c], spreads[:, c]) for c in range(scale.size)]


def _channel_row(c, scale, mean_diff, ratio, spreads):
    """One row of :func:`channel_statistics` from per-node ``(K,)`` arrays; ``ratio`` counts where ``spreads``."""
    worst = int(np.argmax(mean_diff))
    row = {"channel": L.CHANNEL_NAMES[c], "index": c, "scale": float(scale),
           "mean_diff_iqr": float(mean_diff[worst]), "worst_node": worst,
           "std_ratio_min": None, "std_ratio_min_node": None,
           "std_ratio_max": None, "std_ratio_max_node": None,
           "pinned_nodes": int(np.sum(~spreads)),
           "degenerate": bool(scale == FALLBACK_SCALE and not spreads.any())}
    row["passes_mean"] = row["mean_diff_iqr"] <= MEAN_DIFF_GOAL_IQR
    row["passes_std"] = None
    if spreads.any():
        nodes = np.flatnonzero(spreads)
        low, high = int(nodes[np.argmin(ratio[nodes])]), int(nodes[np.argmax(ratio[nodes])])
        row.update(std_ratio_min=float(ratio[low]), std_ratio_min_node=low,
                   std_ratio_max=float(ratio[high]), std_ratio_max_node=high)
        row["passes_std"] = STD_RATIO_GOAL[0] <= row["std_ratio_min"] and row["std_ratio_max"] <= STD_RATIO_GOAL[1]
    row["passes"] = None if row["degenerate"] else row["passes_mean"] and row["passes_std"] is not False
    return row


@dataclass
class DynamicsDefect:
    """Per-trajectory dynamics defect, every field of shape ``(N,)``.

    ``max`` and ``rms``: max and RMS over intervals and state channels of
    ``(X[1:] − x_next) / scale`` (NaN where not ``valid``); ``t_f``: the final time used;
    ``t_f_estimate``: :func:`scvx.estimate_t_f`; ``valid``: false where a usable t_f could not be
    found or the flow is not finite (e.g. a non-positive mass).
    """

    max: np.ndarray
    rms: np.ndarray
    t_f: np.ndarray
    t_f_estimate: np.ndarray
    valid: np.ndarray

    @property
    def failures(self):
        return int(np.sum(~self.valid))


def dynamics_defect(trajectories, scale, problem=None):
    """How far consecutive nodes of each trajectory are from the FOH-discretized dynamics.

    ``trajectories (N, K, 17)`` physical; ``scale (17,)`` (only the 14 state channels are used);
    ``problem``: the vehicle constants (default ``Problem()``, shared by all training problems).

    The trajectories carry no t_f. :func:`scvx.estimate_t_f` (trapezoidal positions) is biased by
    about 1% on exact solutions, which alone leaves normalized defects of ~0.03 in ω, so it is
    refined by one Gauss–Newton step on the normalized defect, using ``Σ = ∂x_next/∂t_f`` of
    the same discretization; the defect is then that of the refined t_f. Costs two
    discretizations (~10 ms each) per trajectory.
    """
    dynamics = LanderDynamics(problem or Problem())
    state_scale = np.asarray(scale, float)[:L.STATE_DIM]
    rows = [_trajectory_defect(dynamics, z, state_scale) for z in np.asarray(trajectories, float)]
    columns = np.array(rows, dtype=float).reshape(-1, 4)
    return DynamicsDefect(max=columns[:, 0], rms=columns[:, 1], t_f=columns[:, 2], t_f_estimate=columns[:, 3],
                          valid=np.isfinite(columns[:, 0]))


def _trajectory_defect(dynamics, z, state_scale):
    """``(max, rms, t_f, t_f_estimate)`` of one ``(K, 17)`` trajectory; NaNs where it fails."""
    t_f_estimate = estimate_t_f(z)
    failed = (math.nan, math.nan, math.nan, t_f_estimate)
    if not (math.isfinite(t_f_estimate) and t_f_estimate > 0):
        return failed
    with np.errstate(all="ignore"):  # a bad sample (m ≤ 0) gives inf/NaN, caught below
        defect, sensitivity = _normalized_defect(dynamics, z, t_f_estimate, state_scale)
        denominator = float(np.sum(sensitivity * sensitivity))
        if not (np.all(np.isfinite(defect)) and np.isfinite(denominator) and denominator > 0):
            return failed
        t_f = t_f_estimate + float(np.sum(sensitivity * defect)) / denominator
        if not t_f > 0:
            return failed
        defect, _ = _normalized_defect(dynamics, z, t_f, state_scale)
    if not np.all(np.isfinite(defect)):
        return failed
    return float(np.max(np.abs(defect))), float(np.sqrt(np.mean(defect * defect))), t_f, t_f_estimate


def _normalized_defect(dynamics, z, t_f, state_scale):
    """``(X[1:] − x_next) / scale`` and ``Σ / scale``, both ``(K − 1, 14)``."""
    result = discretize(dynamics, z[:, :L.STATE_DIM], z[:, L.T], t_f)
    return (z[1:, :L.STATE_DIM] - result.x_next) / state_scale, result.Sigma / state_scale


def quaternion_norm_error(trajectories):
    """``max_k |‖q_k‖ − 1|`` per trajectory, ``(N, K, 17) -> (N,)``."""
    norms = np.linalg.norm(np.asarray(trajectories, float)[..., L.Q], axis=-1)
    return np.max(np.abs(norms - 1.0), axis=-1)


def mass_nonincreasing(trajectories, tol=MASS_INCREASE_TOL):
    """Whether ``m_{k+1} − m_k ≤ tol`` at every interval, ``(N, K, 17) -> (N,)`` bool.

    ``tol`` is in non-dimensional mass (see ``MASS_INCREASE_TOL``).
    """
    return np.all(np.diff(np.asarray(trajectories, float)[..., L.M], axis=-1) <= tol, axis=-1)


@dataclass
class EnergyRecord:
    """The reverse-process batch at one step and its per-point negative network energy.

    ``role``: ``"noise"`` (first step, ``schedule.sampling_start`` ≈ T), ``"middle"`` (visited step closest to T/2) or
    ``"sample"`` (the final x_0, scored at t = 0); ``step``: the schedule step scored;
    ``trajectories (n, K, C)``: the batch in physical units (for ``"noise"`` the unscaled
    Gaussian draw); ``negative_energy (n, K, C)``: ``−e_θ(x, t) = −½ (x − f_θ(x, t))²`` in scaled
    units (the log-density energy of step t would divide by σ_t).
    """

    role: str
    step: int
    trajectories: np.ndarray
    negative_energy: np.ndarray

    @property
    def node_negative_energy(self):
        """Negative energy per trajectory point (summed over channels), ``(n, K)``."""
        return self.negative_energy.sum(axis=-1)


def record_energies(pipeline, n=ENERGY_SAMPLES, seed=0, sampler="ddim", steps=None):
    """Sample ``n`` trajectories and score the batch at t = T−1, ≈ T/2 and 0: three :class:`EnergyRecord`."""
    if not pipeline.model.has_energy:
        raise TypeError("the model is ε-parameterized: it has no energy to record "
                        "(train it with parameterization 'energy')")
    middle_target = (pipeline.schedule.train_steps - 1) / 2
    captured = {}

    def capture(t, x):
        if "noise" not in captured:  # the first visited step: the initial Gaussian draw
            captured["noise"] = (t, x.detach().clone())
        elif t == -1:
            captured["sample"] = (0, x.detach().clone())
        middle = captured.get("middle")
        if t >= 0 and (middle is None or abs(t - middle_target) < abs(middle[0] - middle_target)):
            captured["middle"] = (t, x.detach().clone())

    ComposedSampler(pipeline).sample(n, sampler=sampler, steps=steps, seed=seed, batch_size=n, callback=capture)
    return [_energy_record(pipeline, role, *captured[role]) for role in ("noise", "middle", "sample")]


def _energy_record(pipeline, role, step, x):
    with torch.no_grad():
        t = torch.full((x.shape[0],), int(step), dtype=torch.long, device=x.device)
        energy = pipeline.model.point_energy(x, t)
    return EnergyRecord(role=role, step=int(step), trajectories=pipeline.to_physical(x),
                        negative_energy=-energy.detach().cpu().double().numpy())


def evaluate_distribution(pipeline, reference, n=1000, seed=0, sampler="ddim", steps=None, out_dir=None,
                          energy_samples=ENERGY_SAMPLES, problem=None, conditions=None, use_site=True,
                          planner_view=False):
    """Compare ``n`` samples of ``pipeline`` with optimizer trajectories ``reference (N, K, 17)``.

    The first ``n`` reference trajectories are used. With ``conditions (N, 20)`` (the reference
    problems' ``condition_vector``) and a conditioned model, sample ``i`` is drawn conditioned on
    reference problem ``i``, so both sets cover the same problems; the report then also has the
    paired error: per trajectory the worst node-channel ``|sample − reference| / IQR``. ``use_site=False``
    hides the site (free-site references); ``planner_view`` inpaints both ends from each reference, as the
    planner samples, and judges the inner nodes only. ``energy_samples`` trajectories are sampled again
    (unconditioned) for the negative-energy record (0, or a model without energy, skips it). With
    ``out_dir``, writes the figures and ``report.json`` there. Returns the report, a JSON-serializable
    dict (see :func:`format_distribution_report`)."""
    reference = np.asarray(reference, float)[:n]
    visits = {"steps": 0, "batches": 0}

    def count_steps(t, x):
        visits["steps" if t >= 0 else "batches"] += 1

    condition = None
    if conditions is not None and pipeline.conditioned:
        condition = np.asarray(conditions, float)[:len(reference)]
        n = len(reference)
    start = time.perf_counter()
    options = dict(sampler=sampler, steps=steps, callback=count_steps, use_site=use_site)
    samples = (_planner_view_samples(pipeline, reference, condition, seed, options) if planner_view
               else ComposedSampler(pipeline).sample(n, seed=seed, condition=condition, **options))
    sample_time_s = time.perf_counter() - start
    scale = pipeline.scaler.unit
    rows = (_inner_statistics if planner_view else channel_statistics)(samples, reference, scale)
    judged = [row for row in rows if row["passes"] is not None]
    defects = {"samples": dynamics_defect(samples, scale, problem),
               "reference": dynamics_defect(reference, scale, problem)}
    sets = {"samples": samples, "reference": reference}
    records = (record_energies(pipeline, energy_samples, seed, sampler, steps)
               if energy_samples > 0 and pipeline.model.has_energy else [])
    report = {
        "n_samples": int(len(samples)), "n_reference": int(len(reference)),
        "sampler": sampler, "steps": visits["steps"] // max(visits["batches"], 1), "seed": int(seed),
        "sample_time_s": sample_time_s, "conditioned": condition is not None,
        "paired_error_iqr": (_summary(np.max(np.abs(samples - reference) / scale, axis=(1, 2)))
                             if condition is not None else None),
        "goal": {"mean_diff_iqr": MEAN_DIFF_GOAL_IQR, "std_ratio": list(STD_RATIO_GOAL)},
        "channels": rows,
        "passes": all(row["passes"] for row in judged),
        "failing_channels": [row["channel"] for row in judged if not row["passes"]],
        "defect": {name: _defect_summary(defect) for name, defect in defects.items()},
        "quaternion_norm_error": {name: _summary(quaternion_norm_error(z)) for name, z in sets.items()},
        "mass_nonincreasing": {"tol": MASS_INCREASE_TOL,
                               **{name: float(np.mean(mass_nonincreasing(z))) for name, z in sets.items()}},
        "energy": [_energy_summary(record) for record in records],
        "figures": [],
    }
    report = json_safe(report)
    if out_dir is not None:
        report["figures"] = _write_figures(samples, reference, records, Path(out_dir))
        with open(Path(out_dir) / "report.json", "w") as f:
            json.dump(report, f, indent=2, allow_nan=False)
    return report


def _inner_statistics(samples, reference, scale):
    """:func:`channel_statistics` over the inner nodes ``1 … K−2``, numbered as in the whole trajectory."""
    rows = channel_statistics(samples[:, 1:-1], reference[:, 1:-1], scale)
    for row in rows:
        row.update({key: value + 1 for key, value in row.items() if key.endswith("node") and value is not None})
    return rows


def _planner_view_samples(pipeline, reference, condition, seed, options):
    """One sample per reference trajectory, its ends inpainted from it as the planner inpaints (site hidden:
    :func:`~difftraj_ros.planning.inpainting.boundary_inpainting`)."""
    def ends(optimum):
        return boundary_inpainting(optimum[0, :L.STATE_DIM], optimum[-1], len(optimum), site=False)

    return np.concatenate([
        ComposedSampler(pipeline, inpainting=ends(optimum)).sample(
            1, seed=seed + i, condition=None if condition is None else condition[i], **options)
        for i, optimum in enumerate(reference)])


def _write_figures(samples, reference, records, out_dir):
    """Write every figure into ``out_dir``; returns the file names."""
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = [figures.plot_trajectories_3d(samples, reference, out_dir / "trajectories_3d.png")]
    paths += figures.plot_channel_funnels(samples, reference, out_dir)
    if records:
        paths.append(figures.plot_negative_energy(records, out_dir / "negative_energy.png"))
    return [Path(path).name for path in paths]


def _summary(values):
    """``count``, ``mean``, ``median``, ``p95``, ``max`` of the finite ``values`` (None when empty)."""
    values = np.asarray(values, float)
    values = values[np.isfinite(values)]
    if values.size == 0:
        return {"count": 0, "mean": None, "median": None, "p95": None, "max": None}
    return {"count": int(values.size), "mean": float(values.mean()), "median": float(np.median(values)),
            "p95": float(np.percentile(values, 95)), "max": float(values.max())}


def _defect_summary(defect):
    return {"max": _summary(defect.max), "rms": _summary(defect.rms), "t_f": _summary(defect.t_f),
            "failures": defect.failures}


def _energy_summary(record):
    node = record.node_negative_energy
    return {"role": record.role, "step": record.step, "n": int(node.shape[0]),
            "node_negative_energy": {"mean": float(node.mean()), "min": float(node.min()), "max": float(node.max())}}


def format_distribution_report(report):
    """The report as a text table (one row per channel) followed by the physical-consistency lines."""
    low, high = report["goal"]["std_ratio"]
    lines = [f"{report['n_samples']} samples ({report['sampler']}, {report['steps']} steps, "
             f"{report['sample_time_s']:.1f} s) vs {report['n_reference']} optimizer trajectories",
             f"goal: worst-node |Δmean| ≤ {report['goal']['mean_diff_iqr']} IQR, std ratio in [{low}, {high}]",
             "",
             f"{'channel':<8} {'|Δmean|/IQR':>11} {'node':>4} {'std ratio':>13} {'pinned':>6}  pass"]
    for row in report["channels"]:
        lines.append(f"{row['channel']:<8} {format_number(row['mean_diff_iqr'], '.3f'):>11} {row['worst_node']:>4} "
                     f"{_ratio_range(row):>13} {row['pinned_nodes']:>6}  {_verdict(row['passes'])}")
    failing = ", ".join(report["failing_channels"]) or "none"
    lines.append(f"overall: {'PASS' if report['passes'] else 'FAIL'} (failing: {failing})")
    paired = report.get("paired_error_iqr")
    if paired:
        lines.append(f"conditioned on the reference problems: paired worst |sample − optimum|/IQR median "
                     f"{format_number(paired['median'], '.3f')}, p95 {format_number(paired['p95'], '.3f')}")
    lines += ["",
              f"{'':<38} {'samples':>24} {'reference':>24}"]
    defect, quaternion = report["defect"], report["quaternion_norm_error"]
    lines += [
        _side_by_side("dynamics defect max/IQR median | p95", defect, lambda d: _pair(d["max"], "median", "p95")),
        _side_by_side("dynamics defect RMS/IQR median | max", defect, lambda d: _pair(d["rms"], "median", "max")),
        _side_by_side("t_f median | max", defect, lambda d: _pair(d["t_f"], "median", "max")),
        _side_by_side("defect failures (no t_f / non-finite)", defect, lambda d: str(d["failures"])),
        _side_by_side("quaternion |‖q‖−1| median | max", quaternion, lambda q: _pair(q, "median", "max")),
        _side_by_side(f"mass non-increasing (tol {report['mass_nonincreasing']['tol']:g})",
                      report["mass_nonincreasing"], lambda fraction: f"{100 * fraction:.1f}%"),
    ]
    for record in report["energy"]:
        energy = record["node_negative_energy"]
        lines.append(f"negative energy per point, {record['role']:<6} t = {record['step']:<4}: "
                     f"mean {format_number(energy['mean'], '.3g')}, range [{format_number(energy['min'], '.3g')}, "
                     f"{format_number(energy['max'], '.3g')}] ({record['n']} samples)")
    return "\n".join(lines)


def _ratio_range(row):
    if row["std_ratio_min"] is None:
        return "n/a"
    return f"{format_number(row['std_ratio_min'], '.2f')}–{format_number(row['std_ratio_max'], '.2f')}"


def _verdict(passes):
    if passes is None:
        return "n/a (no spread, fallback scale)"
    return "yes" if passes else "NO"


def _pair(summary, first, second):
    if summary["count"] == 0:
        return "n/a"
    return f"{summary[first]:.2e} | {summary[second]:.2e}"


def _side_by_side(label, by_set, text):
    return f"{label:<38} {text(by_set['samples']):>24} {text(by_set['reference']):>24}"
