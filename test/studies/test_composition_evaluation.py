"""Composition evaluation: counting helpers on hand-built data, reports and figures on a tiny model."""

import json

import numpy as np
import pytest

from difftraj_ros.core import layout as L
from difftraj_ros.core.risk_map import RiskMap
from difftraj_ros.diffusion.pipeline import TrajectoryPipeline
from difftraj_ros.studies import composition_evaluation as ce

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
K = 20
STEPS = 3


@pytest.fixture(scope="module")
def tiny_pipeline(tiny_model_file):
    return TrajectoryPipeline.from_file(tiny_model_file, device="cpu")


def trajectories_with_positions(positions):
    """``(N, K, 17)`` zeros with ``r`` set to ``positions (N, K, 3)``."""
    positions = np.asarray(positions, float)
    z = np.zeros(positions.shape[:2] + (L.CHANNELS,))
    z[..., L.R] = positions
    return z


def assert_written(out_dir, report):
    assert json.loads((out_dir / "report.json").read_text()) == report
    assert report["figures"]
    for name in report["figures"]:
        assert (out_dir / name).read_bytes()[:8] == PNG_MAGIC


def test_glideslope_violations_are_counted_at_the_known_nodes():
    landing = np.array([2.0, -1.0, 0.5])
    height = np.linspace(3.0, 0.0, K)
    positions = np.zeros((2, K, 3))
    positions[:, :, 2] = height                 # straight down onto the landing node: inside the cone
    for k in (3, 7, 12):
        positions[0, k, 0] = 2.0 * height[k]     # tan 30° · 2h > h: outside
    positions += landing                         # the apex follows the sample's own landing node
    z = trajectories_with_positions(positions)

    violated = ce.glideslope_violations(z, 30.0)

    assert violated.shape == (2, K - 1)
    assert np.flatnonzero(violated[0]).tolist() == [3, 7, 12] and not violated[1].any()
    summary = ce.glideslope_summary(z, 30.0, seconds=1.0)
    assert summary["segments"] == 2 * (K - 1) and summary["violating_segments"] == 3
    assert summary["segment_share"] == pytest.approx(3 / 38) and summary["trajectory_share"] == 0.5
    assert summary["per_node_share"][7] == 0.5 and summary["time_per_sample_s"] == 0.5
    z[1, 5, 0] = np.nan
    assert ce.glideslope_violations(z, 30.0)[1].tolist() == [k == 5 for k in range(K - 1)]


def test_landing_risk_on_a_hand_built_map():
    risk = np.zeros((4, 4))
    risk[2, 3] = 1.0                             # the cell centered at (3.5, 2.5)
    risk_map = RiskMap(risk, origin=(0.0, 0.0), resolution=1.0)
    positions = np.zeros((4, K, 3))
    positions[:, -1, :2] = [[3.5, 2.5], [0.5, 0.5], [np.nan, 1.0], [3.0, 2.5]]

    landed = ce.landing_risk(trajectories_with_positions(positions), risk_map)

    np.testing.assert_allclose(landed, [1.0, 0.0, np.nan, 0.5])
    assert ce.high_risk(landed, 0.1).tolist() == [True, False, True, True]
    summary = ce.risk_summary(landed, 0.1, seconds=2.0)
    assert summary["high_risk"] == 3 and summary["high_risk_share"] == 0.75
    assert summary["mean_risk"] == pytest.approx(0.5) and summary["time_per_sample_s"] == 0.5


def test_side_of_the_waypoint_on_constructed_trajectories():
    positions = np.zeros((4, K, 3))
    positions[:, ce.AFTER_WAYPOINT_NODE, :2] = [[2.0, 1.0], [2.0, -1.0], [2.0, 0.0], [0.0, 3.0]]
    z = trajectories_with_positions(positions)   # all start at (0, 0); waypoint (1, 0) heads +x

    assert ce.left_of_waypoint(z, (1.0, 0.0)).tolist() == [True, False, False, True]
    assert ce.side_split(z, (1.0, 0.0)) == {"left": 2, "right": 2, "left_share": 0.5}


def test_glideslope_report_and_figures(tiny_pipeline, tmp_path):
    report = ce.evaluate_glideslope(tiny_pipeline, n=4, steps=STEPS, out_dir=tmp_path)

    for name in ("plain", "composed"):
        assert report[name]["segments"] == 4 * (K - 1)
        assert 0.0 <= report[name]["segment_share"] <= 1.0 and report[name]["time_per_sample_s"] > 0
    assert report["paper"]["composed"] == 0.045 and set(report["goal"]) == {"composed_max", "met", "better_than_plain"}
    assert_written(tmp_path, report)
    assert "glideslope 30°" in ce.format_glideslope_report(report)


def test_risk_report_and_figures(tiny_pipeline, tmp_path):
    report = ce.evaluate_risk(tiny_pipeline, maps=2, n_per_map=4, steps=STEPS, out_dir=tmp_path)

    assert [row["seed"] for row in report["per_map"]] == [0, 1]
    for name in ("plain", "composed"):
        assert report[name]["n"] == 8 and 0.0 <= report[name]["high_risk_share"] <= 1.0
    assert report["paper"]["plain"] == 0.11 and "met" in report["goal"]
    assert_written(tmp_path, report)
    assert "map" in ce.format_risk_report(report)


def test_inpainting_meets_the_constraints_and_splits_every_sample(tiny_pipeline, tmp_path):
    report = ce.evaluate_inpainting(tiny_pipeline, n=4, steps=STEPS, out_dir=tmp_path)

    waypoint = report["waypoint"]
    largest = max(np.max(np.abs(report["initial_state"])), abs(waypoint["r_x"]), abs(waypoint["r_y"]))
    assert report["max_error"] == 0.0
    assert report["max_error_before_overwrite"] <= 1e-5 * largest     # float32 round-off through the scaler
    assert report["constrained_entries"] == L.STATE_DIM + 2
    assert report["split"]["left"] + report["split"]["right"] == 4
    assert report["split_initial_state_only"]["left"] + report["split_initial_state_only"]["right"] == 4
    assert_written(tmp_path, report)
    assert "waypoint" in ce.format_inpainting_report(report)


def test_cost_has_a_positive_time_for_every_variant(tiny_pipeline):
    report = ce.evaluate_cost(tiny_pipeline, n=2, steps=2)

    names = [row["variant"] for row in report["rows"]]
    assert names == ["plain", "glideslope", "risk", "inpainting", "glideslope + ula", "glideslope + mala",
                     "glideslope + hmc"]
    assert all(row["time_per_sample_s"] > 0 for row in report["rows"])
    assert [row["mcmc"] for row in report["rows"]][-3:] == ["ula", "mala", "hmc"]
    json.dumps(report, allow_nan=False)
    assert "glideslope + hmc" in ce.format_cost_report(report)
