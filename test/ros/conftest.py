"""The ``harness`` fixture: a planner node (the bundled model, a log in tmp_path) with a feeder."""

import pytest

from planner_harness import Harness


@pytest.fixture
def harness(executor, ros_context, bundled_pipeline, tmp_path):
    return Harness(executor, ros_context, bundled_pipeline, tmp_path)
