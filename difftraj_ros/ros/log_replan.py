"""Recorded planner logs as development data: re-plan every logged request and compare.

``difftraj mcap replan LOG [--param k=v ...] [--out DIR]``: each attempt the planner logged with its
inputs (the state it planned from, the risk map, the keep-out volumes when present, and the
configuration in force, which the node logs on ``<node>/configuration`` as JSON,
:func:`~difftraj_ros.ros.plan_log.configuration_msg`) is planned again with the current code, the
logged configuration and the given parameter overrides, chaining the last accepted plan as the node
did (its ``previous``). Each plan is compared with the logged one: status, landing site, t_f and fuel,
the trajectory difference (the largest distance between the positions of the same node, m) and the
planning time. An attempt the node answered without planning (no input, stale input) logged no
inputs and is not re-planned. Autoware and Apollo check a planner change this way against recorded
drives; here it is the way to check one against recorded flights
(docs/planner_node.md).
"""

import json
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from difftraj_ros.core import layout as L
from difftraj_ros.diffusion.checkpoint import planner_model
from difftraj_ros.diffusion.pipeline import TrajectoryPipeline
from difftraj_ros.figures.plan import save_figure
from difftraj_ros.figures.replan import worst_differences_figure
from difftraj_ros.planning.planner import Planner, PlanStatus
from difftraj_ros.ros import conversions
from difftraj_ros.ros.configuration import check_model
from difftraj_ros.ros.interfaces import CONFIGURATION
from difftraj_ros.ros.keep_out_input import keep_outs_from_msg
from difftraj_ros.ros.mcap_reader import decode, read_messages
from difftraj_ros.ros.parameters import default_parameters, from_parameters

STATE_TYPE, MAP_TYPE = "difftraj_msgs/msg/LanderState", "nav_msgs/msg/OccupancyGrid"
KEEP_OUTS_TYPE = "difftraj_msgs/msg/KeepOutArray"
TRAJECTORY_TYPE, STATUS_TYPE = "difftraj_msgs/msg/Trajectory", "difftraj_msgs/msg/PlanStatus"


@dataclass
class LoggedAttempt:
    """One logged attempt that planned: ``state (14,)``, the OccupancyGrid ``map_msg``, the ``keep_outs``
    in force (a tuple of KeepOut; empty: none logged), the parameter ``values`` in force (None: the log holds
    none, an older log), and its logged outcome: ``status``, ``trajectory (K, 17)`` and ``t_f`` (None / NaN
    when not accepted), ``time_total`` (s)."""

    plan_id: int
    state: np.ndarray
    map_msg: object
    keep_outs: tuple
    values: dict
    status: PlanStatus
    message: str
    trajectory: object
    t_f: float
    time_total: float


def logged_attempts(path):
    """The :class:`LoggedAttempt` s of the planner log ``path``, in log order."""
    values = map_msg = state = None
    keep_outs, trajectories, attempts = (), {}, []
    for logged in read_messages(path):
        leaf = logged.topic.rsplit("/", 1)[-1]
        if leaf == CONFIGURATION.rsplit("/", 1)[-1]:
            values = json.loads(decode(logged).data)
        elif logged.type_name == MAP_TYPE:
            map_msg = decode(logged)
        elif logged.type_name == KEEP_OUTS_TYPE:
            msg = decode(logged)
            keep_outs = keep_outs_from_msg(msg, msg.header.frame_id)
        elif logged.type_name == STATE_TYPE:
            state = conversions.state_from_msg(decode(logged))
        elif logged.type_name == TRAJECTORY_TYPE and leaf == "trajectory":
            msg = decode(logged)
            trajectories[msg.plan_id] = conversions.trajectory_from_msg(msg)
        elif logged.type_name == STATUS_TYPE:
            msg = decode(logged)
            if msg.plan_id == 0:   # an input rejection, not an attempt
                continue
            if state is not None:   # its inputs were logged: this attempt planned
                trajectory, t_f = trajectories.pop(msg.plan_id, (None, float("nan")))
                attempts.append(LoggedAttempt(msg.plan_id, state, map_msg, keep_outs, values, PlanStatus(msg.status),
                                              msg.status_message, trajectory, t_f, msg.time_total))
            state = None
    return attempts


def build_planner(values):
    """A warmed-up :class:`Planner` for flat parameter ``values``, as the node builds it (torch threads set)."""
    settings, config = from_parameters(values)
    model_file = settings.model_path or planner_model(config.composition.mcmc.kind != "none")
    pipeline = TrajectoryPipeline.from_file(model_file, device="cpu")
    check_model(pipeline, config)
    torch.set_num_threads(settings.torch_threads)
    planner = Planner(pipeline, config)
    planner.warm_up()
    return planner, settings


def replan(path, overrides=None):
    """Re-plan every logged attempt of ``path`` with ``overrides`` (``{name: value}``): ``(rows, paths,
    configured)``, one :func:`compare` row and one ``(logged, re-planned)`` trajectory pair (None where not
    accepted) each, and whether the log held its configuration."""
    rows, paths, built, previous, configured = [], [], (None, None), None, True
    for attempt in logged_attempts(path):
        configured &= attempt.values is not None
        values = {**(attempt.values or default_parameters()), **(overrides or {})}
        if values != built[0]:
            built = values, build_planner(values)
        planner, settings = built[1]
        risk_map = conversions.risk_map_from_msg(attempt.map_msg, unknown_risk=settings.unknown_risk)
        begin = time.perf_counter()
        plan = planner.plan(attempt.state, risk_map, previous=previous, keep_outs=attempt.keep_outs or None)
        rows.append(compare(attempt, plan, time.perf_counter() - begin))
        paths.append((attempt.trajectory, plan.trajectory))
        previous = plan if plan.status.accepted else previous
    return rows, paths, configured


def compare(attempt, plan, seconds):
    """The row of one attempt: logged and re-planned status, landing site, t_f, fuel, time (s), and their
    differences (NaN where either plan has no trajectory)."""
    logged_site = attempt.trajectory[-1, L.R_XY] if attempt.trajectory is not None else None
    both = attempt.trajectory is not None and plan.trajectory is not None
    logged_fuel = float(attempt.trajectory[0, L.M] - attempt.trajectory[-1, L.M]) if logged_site is not None \
        else float("nan")
    gap = float(np.max(np.linalg.norm(plan.trajectory[:, L.R] - attempt.trajectory[:, L.R], axis=1))) if both \
        else float("nan")
    return {
        "plan_id": attempt.plan_id, "status_logged": attempt.status.name, "status": plan.status.name,
        "site_logged": None if logged_site is None else logged_site.tolist(),
        "site": None if plan.landing_site is None else [float(c) for c in plan.landing_site],
        "site_difference": float(np.linalg.norm(plan.landing_site - logged_site)) if both else float("nan"),
        "t_f_logged": attempt.t_f, "t_f": plan.t_f, "t_f_difference": abs(plan.t_f - attempt.t_f),
        "fuel_logged": logged_fuel, "fuel": plan.fuel, "fuel_difference": abs(plan.fuel - logged_fuel),
        "trajectory_difference": gap, "time_logged": attempt.time_total, "time": seconds,
    }


COLUMNS = (("plan", "plan_id", "{}"), ("logged", "status_logged", "{}"), ("now", "status", "{}"),
           ("site diff", "site_difference", "{:.3g}"), ("t_f logged", "t_f_logged", "{:.6g}"), ("t_f", "t_f", "{:.6g}"),
           ("fuel diff", "fuel_difference", "{:.3g}"), ("trajectory diff", "trajectory_difference", "{:.3g}"),
           ("time logged (s)", "time_logged", "{:.3g}"), ("time (s)", "time", "{:.3g}"))


def summary(rows):
    """The comparison in numbers: attempts, same statuses, the largest site, t_f and trajectory differences."""
    def largest(key):
        finite = [row[key] for row in rows if np.isfinite(row[key])]
        return max(finite) if finite else 0.0
    return {"attempts": len(rows), "same_status": sum(row["status"] == row["status_logged"] for row in rows),
            "largest_site_difference": largest("site_difference"), "largest_t_f_difference": largest("t_f_difference"),
            "largest_trajectory_difference": largest("trajectory_difference")}


def table(rows):
    """The rows as a Markdown table (:data:`COLUMNS`)."""
    lines = ["| " + " | ".join(title for title, _, _ in COLUMNS) + " |", "|" + "---|" * len(COLUMNS)]
    for row in rows:
        lines.append("| " + " | ".join(form.format(row[key]) for _, key, form in COLUMNS) + " |")
    return "\n".join(lines)


def run(path, overrides, out_dir):
    """Re-plan log ``path`` with ``overrides`` and write ``out_dir``/replan.json, replan.md and replan.png;
    returns the text to print (the table and the summary)."""
    rows, paths, configured = replan(path, overrides)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    numbers = summary(rows)
    note = "" if configured else " (the log holds no configuration: the node's defaults were used)"
    report = {"log": str(path), "overrides": overrides, "configured": configured, "summary": numbers, "attempts": rows}
    (out_dir / "replan.json").write_text(json.dumps(report, indent=1, default=float))
    text = (f"{path}: {numbers['attempts']} attempts re-planned with {overrides or 'no overrides'}{note}\n"
            f"{table(rows)}\n\nsame status {numbers['same_status']} of {numbers['attempts']}; largest differences: "
            f"site {numbers['largest_site_difference']:.3g}, t_f {numbers['largest_t_f_difference']:.3g}, "
            f"trajectory {numbers['largest_trajectory_difference']:.3g}")
    (out_dir / "replan.md").write_text(text + "\n")
    save_figure(worst_differences_figure(rows, paths), out_dir / "replan.png")
    return text + f"\nwritten: {out_dir / 'replan.json'}, {out_dir / 'replan.md'}, {out_dir / 'replan.png'}"
