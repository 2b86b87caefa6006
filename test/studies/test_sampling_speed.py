"""The sampling-speed study (difftraj_ros.studies.sampling_speed) on tiny settings."""

import math

from difftraj_ros.diffusion.pipeline import TrajectoryPipeline
from difftraj_ros.studies.figures import plot_sampling_grid
from difftraj_ros.studies.sampling_speed import planner_requests, sampling_grid


def test_grid_rows_per_model_and_setting(tiny_model_file, tmp_path):
    tiny = TrajectoryPipeline.from_file(tiny_model_file, device="cpu")
    requests = planner_requests(2, seed=0)
    assert len(requests) == 2 and requests[0][0].shape == (14,)
    rows = sampling_grid({"a": tiny, "b": tiny}, requests, candidates=(3,), steps=(2, 3))
    assert [(r["model"], r["steps"]) for r in rows] == [("a", 2), ("b", 2), ("a", 3), ("b", 3)]
    for row in rows:
        assert row["p50_ms"] > 0 and 0.0 <= row["glideslope_violating_share"] <= 1.0
        assert 0.0 <= row["admitted_share"] <= 1.0 and (math.isnan(row["best_risk_mean"]) or row["best_risk_mean"] >= 0)
    rows = [dict(r, model="student" if r["model"] == "a" else "teacher") for r in rows]
    path = plot_sampling_grid({"projection": rows}, tmp_path / "grid.png")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
