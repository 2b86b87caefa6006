"""Figures of the distribution evaluation (the paper's results section), written as PNG files.

Trajectories are ``(N, K, 17)`` physical arrays in the layout of :mod:`difftraj_ros.core.layout`.
Figures are built as ``matplotlib.figure.Figure`` objects rendered by the Agg canvas: no pyplot
state, no display and nothing to close, so plotting is safe from any thread or headless node.
Colors follow the paper: diffusion samples green (solid mean), optimizer black/grey (dotted mean).
"""

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from difftraj_ros.core import layout as L
from difftraj_ros.figures.plan import VIOLATION_COLOR, draw_risk_map, save_figure

DIFFUSION_COLOR = "tab:green"
OPTIMIZER_COLOR = "black"
OPTIMIZER_FUNNEL = "grey"
REFERENCE_3D_COLOR = "red"

CHANNEL_GROUPS = (
    ("position", (0, 1, 2)),
    ("velocity", (3, 4, 5)),
    ("quaternion", (6, 7, 8, 9)),
    ("angular_rate", (10, 11, 12)),
    ("mass", (13,)),
    ("thrust", (14, 15, 16)),
)
UNITS = {"quaternion": "unitless", "angular_rate": "rad / non-dimensional time"}


def plot_trajectories_3d(samples, reference, path, count=100, n_random=50, seed=0):
    """3-D positions; returns ``path``.

    Left (the paper's trajectory figure): ``count`` samples with nodes colored by node index
    (time) and ``count`` optimizer trajectories in red. Right (its mean figure): both mean paths
    and ``n_random`` random trajectories of each set.
    """
    samples, reference = np.asarray(samples, float), np.asarray(reference, float)
    figure = Figure(figsize=(13, 6), layout="constrained")
    left = figure.add_subplot(1, 2, 1, projection="3d")
    shown = samples[:count]
    nodes = np.broadcast_to(np.arange(shown.shape[1]), shown.shape[:2])
    for z in shown:
        left.plot(*z[:, L.R].T, color="grey", linewidth=0.4, alpha=0.4)
    points = left.scatter(*shown[..., L.R].reshape(-1, 3).T, c=nodes.ravel(), cmap="viridis", s=4)
    for z in reference[:count]:
        left.plot(*z[:, L.R].T, color=REFERENCE_3D_COLOR, linewidth=0.6, alpha=0.6)
    figure.colorbar(points, ax=left, shrink=0.6, pad=0.12, label="node k (time)")
    left.set_title(f"{len(shown)} diffusion samples, {min(count, len(reference))} optimizer (red)")
    right = figure.add_subplot(1, 2, 2, projection="3d")
    rng = np.random.default_rng(seed)
    for data, color, style, name in ((samples, DIFFUSION_COLOR, "-", "diffusion"),
                                     (reference, OPTIMIZER_COLOR, ":", "optimizer")):
        for z in _random_subset(data, n_random, rng):
            right.plot(*z[:, L.R].T, color=color, linewidth=0.5, alpha=0.25)
        right.plot(*data[..., L.R].mean(axis=0).T, color=color, linestyle=style, linewidth=2.5,
                   label=f"{name} mean ({len(data)})")
    right.legend(loc="upper left")
    right.set_title(f"means and {n_random} random trajectories of each")
    for axes in (left, right):
        _label_3d(axes)
    return save_figure(figure, path)


def plot_channel_funnels(samples, reference, out_dir, n_random=50, seed=0):
    """Per channel vs node: both means, ±1σ funnels and ``n_random`` random trajectories of each.

    One PNG per channel group (``channels_position.png``, ``…_velocity``, ``…_quaternion``,
    ``…_angular_rate``, ``…_mass``, ``…_thrust``) with one subplot per channel; returns the paths.
    """
    samples, reference = np.asarray(samples, float), np.asarray(reference, float)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    subsets = (_random_subset(samples, n_random, rng), _random_subset(reference, n_random, rng))
    paths = []
    for group, channels in CHANNEL_GROUPS:
        figure = Figure(figsize=(5.5 * len(channels), 4.5), layout="constrained")
        for i, c in enumerate(channels):
            axes = figure.add_subplot(1, len(channels), i + 1)
            _plot_funnel(axes, samples, reference, subsets, c)
            axes.set_xlabel("node k")
            axes.set_ylabel(f"{L.CHANNEL_NAMES[c]} ({UNITS.get(group, 'non-dimensional')})")
            axes.set_title(L.CHANNEL_NAMES[c])
        figure.axes[0].legend(loc="best", fontsize="small")
        paths.append(save_figure(figure, out_dir / f"channels_{group}.png"))
    return paths


def _plot_funnel(axes, samples, reference, subsets, c):
    nodes = np.arange(samples.shape[1])
    styles = ((samples, subsets[0], DIFFUSION_COLOR, DIFFUSION_COLOR, "-", "diffusion"),
              (reference, subsets[1], OPTIMIZER_COLOR, OPTIMIZER_FUNNEL, ":", "optimizer"))
    for data, subset, color, funnel, style, name in styles:
        mean, std = data[:, :, c].mean(axis=0), data[:, :, c].std(axis=0)
        axes.plot(nodes, subset[:, :, c].T, color=color, linewidth=0.5, alpha=0.2)
        axes.fill_between(nodes, mean - std, mean + std, color=funnel, alpha=0.25, label=f"{name} ±1σ")
        axes.plot(nodes, mean, color=color, linestyle=style, linewidth=2.0, label=f"{name} mean")


def plot_negative_energy(records, path):
    """One column per :class:`evaluation.EnergyRecord` (t = T, ≈T/2, 0); returns ``path``.

    Top: 3-D positions, each node colored by its negative energy (summed over channels).
    Bottom: histogram of those per-point negative energies.
    """
    figure = Figure(figsize=(6 * len(records), 10), layout="constrained")
    for i, record in enumerate(records):
        energy = record.node_negative_energy
        positions = record.trajectories[..., L.R]
        top = figure.add_subplot(2, len(records), i + 1, projection="3d")
        for z in positions:
            top.plot(*z.T, color="grey", linewidth=0.3, alpha=0.3)
        points = top.scatter(*positions.reshape(-1, 3).T, c=energy.ravel(), cmap="viridis", s=6)
        figure.colorbar(points, ax=top, shrink=0.6, pad=0.12, label="negative energy per point (scaled units)")
        top.set_title(f"{record.role}: t = {record.step}")
        _label_3d(top)
        bottom = figure.add_subplot(2, len(records), len(records) + i + 1)
        bottom.hist(energy.ravel(), bins=50, color=DIFFUSION_COLOR, alpha=0.8)
        bottom.set_xlabel("negative energy per point (scaled units)")
        bottom.set_ylabel("count (points)")
        bottom.set_title(f"{energy.size} points of {energy.shape[0]} trajectories")
    return save_figure(figure, path)


def _random_subset(data, count, rng):
    return data[rng.choice(len(data), size=min(count, len(data)), replace=False)]


def _label_3d(axes):
    axes.set_xlabel("x (non-dimensional)")
    axes.set_ylabel("y (non-dimensional)")
    axes.set_zlabel("z, up (non-dimensional)")


# --- composition evaluation (composition_evaluation.py) ---------------------------------------

PLAIN_COLOR = "dimgrey"
LEFT_COLOR = "tab:blue"
RIGHT_COLOR = "tab:orange"
SHOWN_TRAJECTORIES = 100


def plot_glideslope_side_view(plain, composed, glideslope_deg, path):
    """Side view of both sets in glideslope-cone coordinates; returns ``path``.

    ``plain``, ``composed``: ``(N, K, 17)`` physical. Each node is drawn at its lateral distance
    ``‖(r_k − r_{K−1})_xy‖`` and height ``(r_k − r_{K−1})_z`` relative to the trajectory's own
    landing node, so every cone shares the apex at the origin; the cone boundary is
    ``height = tan γ · distance`` and nodes below it (violating) are red. Up to
    ``SHOWN_TRAJECTORIES`` of each set.
    """
    figure = Figure(figsize=(13, 5.5), layout="constrained")
    slope = np.tan(np.radians(glideslope_deg))
    panels = ((plain, PLAIN_COLOR, "plain model"), (composed, DIFFUSION_COLOR, "composed with the glideslope"))
    for i, (data, color, name) in enumerate(panels):
        axes = figure.add_subplot(1, 2, i + 1, sharex=figure.axes[0] if i else None,
                                  sharey=figure.axes[0] if i else None)
        relative = np.asarray(data, float)[:SHOWN_TRAJECTORIES, :, L.R]
        relative = relative - relative[:, -1:, :]
        distance, height = np.linalg.norm(relative[..., :2], axis=-1), relative[..., 2]
        axes.plot(distance.T, height.T, color=color, linewidth=0.6, alpha=0.5)
        outside = slope * distance[:, :-1] > height[:, :-1]
        axes.scatter(distance[:, :-1][outside], height[:, :-1][outside], color=VIOLATION_COLOR, s=10, zorder=3,
                     label=f"violating nodes ({int(outside.sum())})")
        reach = max(float(np.nanmax(distance, initial=0.0)), 1e-3)
        axes.plot([0.0, reach], [0.0, slope * reach], color=OPTIMIZER_COLOR, linestyle="--",
                  label=f"glideslope {glideslope_deg:g}°")
        axes.fill_between([0.0, reach], [0.0, slope * reach], min(float(np.nanmin(height, initial=0.0)), 0.0),
                          color=VIOLATION_COLOR, alpha=0.08)
        axes.set_xlabel("lateral distance from the landing node (non-dimensional)")
        axes.set_ylabel("height above the landing node (non-dimensional)")
        axes.set_title(f"{name}: {len(relative)} trajectories")
        axes.legend(loc="upper left", fontsize="small")
    return save_figure(figure, path)


def plot_glideslope_per_node(plain_share, composed_share, glideslope_deg, path):
    """Bar plot of the share of trajectories violating the glideslope at each node ``k < K − 1``.

    ``plain_share``, ``composed_share``: ``(K − 1,)`` fractions in [0, 1]; returns ``path``.
    """
    plain_share, composed_share = np.asarray(plain_share, float), np.asarray(composed_share, float)
    nodes = np.arange(plain_share.size)
    figure = Figure(figsize=(10, 4.5), layout="constrained")
    axes = figure.add_subplot(1, 1, 1)
    width = 0.4
    axes.bar(nodes - width / 2, 100 * plain_share, width, color=PLAIN_COLOR,
             label=f"plain ({100 * plain_share.mean():.1f}% of segments)")
    axes.bar(nodes + width / 2, 100 * composed_share, width, color=DIFFUSION_COLOR,
             label=f"composed ({100 * composed_share.mean():.1f}% of segments)")
    axes.set_xticks(nodes)
    axes.set_xlabel("node k (segment)")
    axes.set_ylabel("trajectories violating (%)")
    axes.set_title(f"glideslope {glideslope_deg:g}° violations per node")
    axes.legend(loc="best")
    return save_figure(figure, path)


def plot_risk_landings(panels, threshold, path):
    """Risk maps as heatmaps with the landing points of each set; returns ``path``.

    ``panels``: a list of ``(risk_map, landings)``, ``landings`` mapping ``"plain"`` and
    ``"composed"`` to ``(xy (N, 2), high (N,) bool)``: the landing points (m) and whether each
    lands where risk > ``threshold``. One column per map, plain on top and composed below;
    high-risk landings are red, the ``threshold`` risk contour is dashed.
    """
    rows = (("plain", PLAIN_COLOR), ("composed", DIFFUSION_COLOR))
    figure = Figure(figsize=(4.2 * len(panels), 8.4), layout="constrained")
    for column, (risk_map, landings) in enumerate(panels):
        for row, (name, color) in enumerate(rows):
            axes = figure.add_subplot(2, len(panels), row * len(panels) + column + 1)
            image, extent = draw_risk_map(axes, risk_map, threshold)
            xy, high = (np.asarray(a) for a in landings[name])
            axes.scatter(*xy[~high].T, color=color, s=10, label=f"risk ≤ {threshold:g}")
            axes.scatter(*xy[high].T, color=VIOLATION_COLOR, s=14, label=f"risk > {threshold:g} ({int(high.sum())})")
            axes.set_xlim(extent[:2])
            axes.set_ylim(extent[2:])
            outside = ~np.all((xy >= extent[::2]) & (xy <= extent[1::2]), axis=1)
            axes.set_title(f"map {column}, {name}: {100 * high.mean():.0f}% high-risk"
                           + (f", {int(outside.sum())} off the map" if outside.any() else ""), fontsize="medium")
            axes.set_xlabel("x (non-dimensional)")
            axes.set_ylabel("y (non-dimensional)")
            axes.legend(loc="upper right", fontsize="x-small")
    figure.colorbar(image, ax=figure.axes, shrink=0.6, label="risk R")
    return save_figure(figure, path)


def plot_risk_per_map(plain_shares, composed_shares, threshold, path):
    """Bar plot of each map's share of high-risk landings, plain vs composed; returns ``path``.

    ``plain_shares``, ``composed_shares``: ``(maps,)`` fractions in [0, 1]; dashed lines are
    their means.
    """
    plain_shares, composed_shares = np.asarray(plain_shares, float), np.asarray(composed_shares, float)
    maps = np.arange(plain_shares.size)
    figure = Figure(figsize=(max(6.0, 0.5 * maps.size + 3), 4.5), layout="constrained")
    axes = figure.add_subplot(1, 1, 1)
    width = 0.4
    for shares, offset, color, name in ((plain_shares, -width / 2, PLAIN_COLOR, "plain"),
                                        (composed_shares, width / 2, DIFFUSION_COLOR, "composed")):
        axes.bar(maps + offset, 100 * shares, width, color=color, label=name)
        axes.axhline(100 * shares.mean(), color=color, linestyle="--", linewidth=1.0,
                     label=f"{name} mean {100 * shares.mean():.1f}%")
    axes.set_xticks(maps)
    axes.set_xlabel("risk map")
    axes.set_ylabel(f"landings with risk > {threshold:g} (%)")
    axes.set_title("high-risk landings per map")
    axes.legend(loc="best", fontsize="small")
    return save_figure(figure, path)


def plot_inpainting_top_view(samples, left, start, waypoint, path, background=None):
    """x–y top view of inpainted samples colored by the side they take; returns ``path``.

    ``samples (N, K, 17)`` physical; ``left (N,)`` bool (left of the start → waypoint line);
    ``start``, ``waypoint``: ``(2,)`` x–y (m); ``background``: optional ``(M, K, 17)`` drawn in
    light grey (e.g. the samples without the waypoint).
    """
    samples, left = np.asarray(samples, float), np.asarray(left, bool)
    figure = Figure(figsize=(7, 6.5), layout="constrained")
    axes = figure.add_subplot(1, 1, 1)
    if background is not None:
        for z in np.asarray(background, float)[:SHOWN_TRAJECTORIES]:
            axes.plot(*z[:, :2].T, color="lightgrey", linewidth=0.5, alpha=0.6)
    for mask, color, name in ((left, LEFT_COLOR, "left"), (~left, RIGHT_COLOR, "right")):
        for z in samples[mask][:SHOWN_TRAJECTORIES]:
            axes.plot(*z[:, :2].T, color=color, linewidth=0.6, alpha=0.5)
        axes.plot([], [], color=color, label=f"{name} ({int(mask.sum())})")
    axes.scatter(*samples[:, -1, :2].T, color=OPTIMIZER_COLOR, s=6, label="landing nodes")
    axes.scatter(*np.asarray(start, float), color=OPTIMIZER_COLOR, marker="*", s=200, zorder=3, label="start")
    axes.scatter(*np.asarray(waypoint, float), color=VIOLATION_COLOR, marker="X", s=150, zorder=3,
                 label="waypoint")
    axes.set_xlabel("x (non-dimensional)")
    axes.set_ylabel("y (non-dimensional)")
    axes.set_aspect("equal", adjustable="datalim")
    axes.set_title(f"{len(samples)} inpainted samples: side taken after the waypoint")
    axes.legend(loc="best", fontsize="small")
    return save_figure(figure, path)


def plot_warmstart(rows, methods, path):
    """Box plots of SCvx iterations and wall time per solve (guess included) per initialization.

    ``rows``: dicts with ``method``, ``iterations``, ``time_s`` and ``converged``; returns ``path``.
    """
    figure = Figure(figsize=(12, 4.5), layout="constrained")
    for i, (key, label) in enumerate((("iterations", "SCvx iterations"), ("time_s", "wall time per solve (s)"))):
        axes = figure.add_subplot(1, 2, i + 1)
        data = [[r[key] for r in rows if r["method"] == method] for method in methods]
        axes.boxplot(data, tick_labels=list(methods), showfliers=True)
        axes.set_ylabel(label)
        converged = [np.mean([r["converged"] for r in rows if r["method"] == m]) for m in methods]
        axes.set_title(label + " — converged: " + ", ".join(f"{100 * c:.0f}%" for c in converged), fontsize="small")
    return save_figure(figure, path)


def plot_sampling_grid(grids, path):
    """The steps × candidates figure of :func:`~difftraj_ros.studies.sampling_speed.sampling_grid`.

    ``grids``: ``{title: rows}``, one column of panels each: the share of candidates the ranking
    admits and the median wall time of one sampling call (ms, log scale), against DDIM steps, one line
    per candidate count, solid for the student and dashed for the teacher; returns ``path``.
    """
    figure = Figure(figsize=(5 * len(grids), 7), layout="constrained")
    for column, (title, rows) in enumerate(grids.items()):
        top = figure.add_subplot(2, len(grids), column + 1)
        bottom = figure.add_subplot(2, len(grids), len(grids) + column + 1)
        counts = sorted({r["candidates"] for r in rows})
        for i, count in enumerate(counts):
            for model, style in (("student", "-"), ("teacher", "--")):
                cell = sorted((r for r in rows if r["candidates"] == count and r["model"] == model),
                              key=lambda r: r["steps"])
                if not cell:
                    continue
                steps = [r["steps"] for r in cell]
                label = f"{count} candidates, {model}"
                top.plot(steps, [r["admitted_share"] for r in cell], style, color=f"C{i}", marker="o", label=label)
                bottom.plot(steps, [r["p50_ms"] for r in cell], style, color=f"C{i}", marker="o")
        top.set_title(title, fontsize="small")
        top.set_ylabel("admitted share")
        top.set_ylim(0, 1)
        bottom.set_ylabel("sampling ms (median)")
        bottom.set_yscale("log")
        bottom.axhline(50, color="k", lw=0.8, ls=":")
        for axes in (top, bottom):
            axes.set_xlabel("DDIM steps")
            axes.grid(alpha=0.3)
    figure.axes[0].legend(fontsize="x-small")
    return save_figure(figure, path)
