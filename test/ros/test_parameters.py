"""Flat ROS parameters of the planner node (difftraj_ros.ros.parameters) and config/planner.yaml."""

import dataclasses
from pathlib import Path

import pytest

from difftraj_ros.core.validation import ConfigError
from difftraj_ros.planning.config import REFINEMENT_SCVX
from difftraj_ros.ros.parameters import (NodeSettings, default_parameters, flatten_planner, from_parameters,
                                             load_parameter_file)
from difftraj_ros.scvx.solver import ScvxSettings

PARAMETER_FILE = Path(__file__).resolve().parents[2] / "config" / "planner.yaml"


def test_the_parameter_file_holds_exactly_the_built_in_defaults():
    assert load_parameter_file(PARAMETER_FILE) == default_parameters()


def test_parameters_round_trip_through_the_config():
    node, config = from_parameters(default_parameters())
    assert node == NodeSettings()
    assert {**dataclasses.asdict(node), **flatten_planner(config)} == default_parameters()
    assert config.glideslope_deg == 30.0 and config.scvx == ScvxSettings(**REFINEMENT_SCVX)
    assert config.composition.risk.nodes == (-5, -4, -3, -2, -1)


def test_zero_glideslope_turns_it_off():
    _, config = from_parameters({"glideslope_deg": 0.0})
    assert config.glideslope_deg is None


@pytest.mark.parametrize("changes, name", [
    ({"candidates": 0}, "candidates"),
    ({"sampler": "euler"}, "sampler"),
    ({"replan_rate_hz": -1.0}, "replan_rate_hz"),
    ({"deadline_s": float("nan")}, "deadline_s"),
    ({"vehicle.T_min": 9.0}, "T_min"),
    ({"composition.risk.weights": [1.0]}, "risk.weights"),
    ({"scvx.backend": "ecos"}, "backend"),
    ({"frame_id": ""}, "frame_id"),
    ({"no_such_parameter": 1}, "no_such_parameter"),
])
def test_bad_parameters_are_rejected_by_name(changes, name):
    with pytest.raises(ConfigError, match=name):
        from_parameters(changes)


def test_a_parameter_file_without_the_node_section_is_rejected(tmp_path):
    path = tmp_path / "other.yaml"
    path.write_text("other_node:\n  ros__parameters: {candidates: 8}\n")
    with pytest.raises(ConfigError, match="planner"):
        load_parameter_file(path)
    path.write_text("/**:\n  ros__parameters:\n    scvx: {max_iterations: 5}\n")
    assert load_parameter_file(path) == {"scvx.max_iterations": 5}
