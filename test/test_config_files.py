"""The files in ``config/`` mirror the dataclass defaults they document (and are read by the same loaders)."""

from pathlib import Path

import pytest

from difftraj_ros.core.validation import load_yaml
from difftraj_ros.scvx.solver import ScvxSettings
from difftraj_ros.vehicle.distribution import ProblemDistribution
from difftraj_ros.vehicle.problem import Problem

CONFIG = Path(__file__).resolve().parents[1] / "config"


@pytest.mark.parametrize("cls, name", [(Problem, "problem.yaml"), (ScvxSettings, "scvx.yaml"),
                                       (ProblemDistribution, "dataset.yaml")])
def test_config_file_equals_the_defaults(cls, name):
    assert load_yaml(cls, CONFIG / name) == cls()
