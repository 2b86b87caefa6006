"""The keep-out study's report (:mod:`~difftraj_ros.studies.keep_out_study`): per method acceptance, t_f against
the straight line's and time; the classes found; the mean-substitution control on two-sided requests; a figure."""

import numpy as np

from difftraj_ros.scvx.detours import CLASSES
from difftraj_ros.studies.keep_out_study import METHODS, SAMPLES


def _median(values):
    values = [v for v in values if v is not None]
    return float(np.median(values)) if values else float("nan")


def method_summary(rows, method):
    """``{accepted, median_t_f_ratio, p50_s, p90_s}`` of ``method`` over ``rows``: its t_f over the straight
    line's on the requests both accept."""
    runs = [row["methods"][method] for row in rows]
    straight = [row["methods"]["straight"] for row in rows]
    ratios = [run["t_f"] / base["t_f"] for run, base in zip(runs, straight) if run["accepted"] and base["accepted"]]
    times = [run["time_s"] for run in runs]
    return {"accepted": sum(run["accepted"] for run in runs), "median_t_f_ratio": _median(ratios),
            "p50_s": float(np.percentile(times, 50)), "p90_s": float(np.percentile(times, 90))}


def is_two_sided(row):
    """Whether the composed samples of ``row`` pass its volume in two classes or more."""
    return sum(k > 0 for k in row["methods"]["composed"]["sample_classes"].values()) > 1


def format_report(report):
    """The table: per method acceptance, median t_f against the straight line's, p50/p90 time; classes."""
    rows = report["rows"]
    methods = [m for m in METHODS if rows and m in rows[0]["methods"]]
    lines = [f"{len(rows)} requests (seed {report['seed']}), one {report['shape']} each, "
             f"{sum(row['active'] for row in rows)} active; {report['wall_s']:.1f} s in all",
             f"{'method':<16}{'accepted':>10}{'t_f / straight':>16}{'p50 s':>8}{'p90 s':>8}"]
    for method in methods:
        summary = method_summary(rows, method)
        lines.append(f"{method:<16}{summary['accepted']:>6}/{len(rows):<3} {summary['median_t_f_ratio']:>15.4f}"
                     f"{summary['p50_s']:>8.3f}{summary['p90_s']:>8.3f}")
    counts = {c: sum(c in row["classes"] for row in rows) for c in CLASSES}
    lines.append("requests with an accepted start passing " + ", ".join(f"{c}: {k}" for c, k in counts.items())
                 + f"; with two classes or more: {sum(len(row['classes']) > 1 for row in rows)}")
    if "composed" in methods:
        two_sided = [row for row in rows if is_two_sided(row)]
        for method in ("composed", "mean"):
            summary = method_summary(two_sided, method) if two_sided else None
            lines.append(f"two-sided requests ({len(two_sided)}), {method}: " + (
                f"accepted {summary['accepted']}, t_f / straight {summary['median_t_f_ratio']:.4f}"
                if summary else "none"))
        for method in ("composed", "mean", "plain"):
            shares = {c: sum(row["methods"][method]["sample_classes"][c] for row in rows) for c in CLASSES}
            inside = sum(row["methods"][method]["samples_inside"] for row in rows)
            lines.append(f"{method} samples: " + ", ".join(f"{c} {k}" for c, k in shares.items())
                         + f"; with a node inside the volume: {inside} of {SAMPLES * len(rows)}")
    refused = {}
    for row in rows:
        for method in methods:
            run = row["methods"][method]
            if not run["accepted"]:
                refused[run["reason"][:50]] = refused.get(run["reason"][:50], 0) + 1
    lines += [f"  refused ({k}x): {reason}" for reason, k in sorted(refused.items(), key=lambda kv: -kv[1])[:6]]
    return "\n".join(lines)


FIGURE_COLORS = {"straight": "tab:blue", "left": "tab:green", "right": "tab:orange"}


def write_figure(report, path):
    """A top view of the request with the most classes found: the volume, the composed samples (grey), the
    three starts' solves (accepted solid, refused dashed) and the composed plan (black); returns ``path``."""
    from matplotlib.figure import Figure
    from matplotlib.patches import Ellipse

    from difftraj_ros.figures.plan import save_figure
    rows = report["rows"]
    row = max(rows, key=lambda r: (len(r["classes"]), r["active"]))
    figure = Figure(figsize=(6, 6))
    axes = figure.add_subplot(1, 1, 1)
    volume = row["volume"]
    axes.add_patch(Ellipse(volume["center"][:2], 2 * volume["semi_axes"][0], 2 * volume["semi_axes"][1],
                           color="tab:brown", alpha=0.5, label=f"{report['shape']} (top view)"))
    composed = row["methods"].get("composed")
    for i, sample in enumerate(composed["sample_positions"] if composed else []):
        axes.plot(*np.array(sample)[:, :2].T, color="0.6", lw=0.7, label="composed samples" if i == 0 else None)
    for start, run in row["starts"].items():
        axes.plot(*np.array(run["positions"])[:, :2].T, color=FIGURE_COLORS[start], ls="-" if run["accepted"] else "--",
                  label=f"SCvx from {start}: " + (f"t_f {run['t_f']:.3f}" if run["accepted"] else "refused"))
    if composed:
        axes.plot(*np.array(composed["positions"])[:, :2].T, color="black",
                  label="composed, refined: " + (f"t_f {composed['t_f']:.3f}" if composed["accepted"] else "refused"))
    axes.set_aspect("equal")
    axes.set_xlabel("x")
    axes.set_ylabel("y")
    axes.legend(fontsize=7)
    return save_figure(figure, path)
