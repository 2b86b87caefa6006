"""The figure of one plan (what ``difftraj demo`` writes), and the drawing helpers the studies share.

Figures are ``matplotlib.figure.Figure`` objects rendered by the Agg canvas (no pyplot state).
"""

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Ellipse

from difftraj_ros.core import layout as L

DPI = 120
VIOLATION_COLOR = "red"


def save_figure(figure, path):
    """Render ``figure`` to ``path`` (folders created) at :data:`DPI`; returns ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=DPI)
    return path


def draw_risk_map(axes, risk_map, threshold):
    """The map as a grey heatmap (origin lower left) and its ``threshold`` contour.

    Returns the image and the map's extent ``(x_min, x_max, y_min, y_max)`` (m).
    """
    height, width = risk_map.risk.shape
    x0, y0 = risk_map.origin
    extent = (x0, x0 + width * risk_map.resolution, y0, y0 + height * risk_map.resolution)
    image = axes.imshow(risk_map.risk, origin="lower", extent=extent, cmap="Greys", vmin=0.0, vmax=1.0, alpha=0.8)
    if risk_map.risk.min() < threshold < risk_map.risk.max():
        axes.contour(*risk_map.cell_centers(), risk_map.risk, levels=[threshold], colors="tab:orange",
                     linestyles="--", linewidths=1.0)
    return image, extent


PLAN_COLOR = "tab:blue"


def plot_plan(risk_map, plan, threshold, glideslope_deg, path, keep_outs=()):
    """One plan (:class:`~difftraj_ros.planning.planner.Plan`): top view over the risk map and side
    view; returns ``path``.

    Top: the candidates coloured by their landing-site risk (green 0 → red 1), the refined plan
    in blue from its start (circle) to its landing site (star), and the widest section of every keep-out
    volume (objects with ``center`` and ``semi_axes``) hatched. Side: altitude against the horizontal
    distance to the landing site, with the glideslope cone (if any).
    """
    figure = Figure(figsize=(12.0, 5.2), layout="constrained")
    top, side = figure.add_subplot(1, 2, 1), figure.add_subplot(1, 2, 2)
    image, extent = draw_risk_map(top, risk_map, threshold)
    for i, volume in enumerate(keep_outs):
        top.add_patch(Ellipse(tuple(volume.center[:2]), 2 * volume.semi_axes[0], 2 * volume.semi_axes[1],
                              facecolor="none", edgecolor="black", hatch="//", linewidth=1.5,
                              label="keep-out" if i == 0 else None))
    colors = [(min(1.0, r), max(0.0, 1.0 - r), 0.0, 0.5) for r in np.nan_to_num(plan.candidate_risks, nan=1.0)]
    for trajectory, color in zip(plan.candidates, colors):
        top.plot(trajectory[:, 0], trajectory[:, 1], color=color, linewidth=0.7)
        top.plot(trajectory[-1, 0], trajectory[-1, 1], "o", color=color, markersize=3)
    if plan.trajectory is not None:
        z = plan.trajectory
        top.plot(z[:, 0], z[:, 1], color=PLAN_COLOR, linewidth=2.5, label=f"plan (t_f {plan.t_f:.2f})")
        top.plot(*z[0, L.R_XY], "o", color=PLAN_COLOR, markersize=8)
        top.plot(*z[-1, L.R_XY], "*", color=PLAN_COLOR, markersize=14)
        distance = np.linalg.norm(z[:, L.R_XY] - z[-1, L.R_XY], axis=1)
        side.plot(distance, z[:, 2], color=PLAN_COLOR, linewidth=2.5, marker=".", label="plan")
        if glideslope_deg:
            reach = np.array([0.0, distance.max() * 1.1])
            side.plot(reach, np.tan(np.radians(glideslope_deg)) * reach, "--", color=VIOLATION_COLOR,
                      label=f"glideslope {glideslope_deg:g}°")
    for trajectory, color in zip(plan.candidates, colors):
        side.plot(np.linalg.norm(trajectory[:, L.R_XY] - trajectory[-1, L.R_XY], axis=1), trajectory[:, 2], color=color,
                  linewidth=0.5)
    top.set_xlim(extent[:2])
    top.set_ylim(extent[2:])
    stage = f" from the {plan.stage}" if plan.stage else ""
    top.set_title(f"{plan.status.name}{stage}: {len(plan.candidates)} candidates, landing risk {plan.landing_risk:.3f}",
                  fontsize="medium")
    top.set_xlabel("x (non-dimensional)")
    top.set_ylabel("y (non-dimensional)")
    side.set_xlabel("horizontal distance to the landing site")
    side.set_ylabel("altitude z")
    side.set_ylim(bottom=0.0)
    for axes in (top, side):
        if axes.get_legend_handles_labels()[0]:
            axes.legend(loc="upper right", fontsize="small")
    figure.colorbar(image, ax=top, shrink=0.8, label="risk R")
    return save_figure(figure, path)
