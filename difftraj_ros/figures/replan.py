"""The figure of ``difftraj mcap replan``: the logged and re-planned trajectories that differ most."""

import numpy as np
from matplotlib.figure import Figure

from difftraj_ros.core import layout as L

WORST = 4   # attempts drawn


def worst_differences_figure(rows, paths):
    """A Figure of the :data:`WORST` attempts of ``rows`` that differ most (a changed status first, then the
    trajectory difference): per attempt the ground track (x, y) and the altitude over the nodes, logged
    dashed, re-planned solid. ``paths``: ``(logged (K, 17) or None, re-planned (K, 17) or None)`` per row."""
    def badness(index):
        row = rows[index]
        gap = row["trajectory_difference"]
        return (row["status"] != row["status_logged"], gap if np.isfinite(gap) else -1.0)
    chosen = sorted(range(len(rows)), key=badness, reverse=True)[:WORST]
    figure = Figure(figsize=(8.0, 2.6 * max(len(chosen), 1)))
    for line, index in enumerate(chosen):
        track = figure.add_subplot(len(chosen), 2, 2 * line + 1)
        altitude = figure.add_subplot(len(chosen), 2, 2 * line + 2)
        row = rows[index]
        for trajectory, style, label in zip(paths[index], ("--", "-"), ("logged", "re-planned")):
            if trajectory is not None:
                track.plot(trajectory[:, L.R_XY][:, 0], trajectory[:, L.R_XY][:, 1], style, label=label)
                altitude.plot(trajectory[:, L.R_Z], style, label=label)
        track.set_title(f"plan {row['plan_id']}: {row['status_logged']} → {row['status']}", fontsize=9)
        track.set_xlabel("x")
        track.set_ylabel("y")
        altitude.set_title(f"trajectory difference {row['trajectory_difference']:.3g}", fontsize=9)
        altitude.set_xlabel("node")
        altitude.set_ylabel("altitude")
        track.legend(fontsize=7)
    figure.tight_layout()
    return figure
