"""The keep-out study (difftraj_ros.studies.keep_out_study): its requests, one request's methods, the report."""

import numpy as np
import pytest

from difftraj_ros.scvx.solver import ScvxSettings
from difftraj_ros.studies import keep_out_report as report_module
from difftraj_ros.studies import keep_out_study as study
from difftraj_ros.vehicle.distribution import ProblemDistribution


@pytest.fixture(scope="module")
def requests():
    return study.keep_out_requests(2, 5, ProblemDistribution(), ScvxSettings(), shape="hill")


def test_requests_put_one_volume_on_the_path_clear_of_both_ends(requests):
    assert len(requests) == 2
    for problem in requests:
        (volume,) = problem.keep_outs
        start, site = np.array(problem.r0[:2]), np.array(problem.landing_site)
        center, radius = np.array(volume.center[:2]), volume.semi_axes[0]
        assert volume.center[2] == 0.0 and study.RADIUS[0] <= radius <= study.RADIUS[1]
        share = (center - start) @ (site - start) / np.sum((site - start) ** 2)
        assert study.FRACTION[0] - 0.1 <= share <= study.FRACTION[1] + 0.1   # sideways offset moves it a little
        assert np.linalg.norm(center - start) >= study.START_CLEARANCE * radius
        assert np.linalg.norm(center - site) >= study.SITE_CLEARANCE * radius
        assert problem.thrust_to_weight >= study.CAPABLE_THRUST_TO_WEIGHT


def test_the_best_of_three_is_never_later_than_the_straight_line_and_the_report_reads(requests, tmp_path):
    row = study.evaluate_request(requests[0], ScvxSettings())
    straight, best = row["methods"]["straight"], row["methods"]["best_of_three"]
    assert set(row["starts"]) == set(study.STARTS)
    assert best["time_s"] == pytest.approx(sum(run["time_s"] for run in row["starts"].values()))
    if straight["accepted"]:
        assert best["accepted"] and best["t_f"] <= straight["t_f"]
    assert all(c in study.CLASSES for c in row["classes"])
    report = {"n": 1, "seed": 5, "shape": "hill", "rows": [row], "wall_s": 1.0}
    text = report_module.format_report(report)
    assert "straight" in text and "best_of_three" in text
    assert report_module.write_figure(report, tmp_path / "keep_outs.png").stat().st_size > 0


def test_the_mean_control_refines_copies_of_the_composed_samples_mean(requests):
    from difftraj_ros.diffusion.checkpoint import default_model
    from difftraj_ros.diffusion.pipeline import TrajectoryPipeline
    pipeline = TrajectoryPipeline.from_file(default_model(False))
    problem = requests[0]
    rows = study.sampled(pipeline, problem, ScvxSettings(), True, seed=3, steps=2)
    composed, mean = rows["composed"], rows["mean"]
    assert sum(composed["sample_classes"].values()) == study.SAMPLES == sum(mean["sample_classes"].values())
    assert max(mean["sample_classes"].values()) == study.SAMPLES   # copies: one class
    copies = np.array(mean["sample_positions"])
    assert np.allclose(copies, copies[0])
    assert np.allclose(copies[0], np.mean(composed["sample_positions"], axis=0), atol=1e-9)
    assert mean["accepted"] == (mean["reason"] == "accepted")
