"""``difftraj bench scvx`` (difftraj_ros.bench.scvx) and ``difftraj solve --reference``."""

import json

import numpy as np
import pytest

from difftraj_ros import cli
from difftraj_ros.bench import scvx as bench
from difftraj_ros.scvx.solver import ScvxSettings
from difftraj_ros.studies.scvx_timing import cold_solves
from difftraj_ros.vehicle.distribution import ProblemDistribution
from difftraj_ros.vehicle.problem import Problem


def test_gap_stats_of_known_rows():
    rows = [{"objective": o, "reference": 1.0, "converged": c, "reference_iterations": 10}
            for o, c in [(1.0, True), (1.002, True), (1.004, True), (1.02, True), (1.03, False)]]
    rows.append({"objective": 5.0, "reference": None, "converged": True})  # no reference: left out
    gaps = bench.gap_stats(rows)
    assert gaps["count"] == 5
    assert gaps["median"] == pytest.approx(0.4)
    assert gaps["max"] == pytest.approx(3.0)
    assert gaps["within_goal"] == pytest.approx(0.6)
    assert gaps["converged_above_false"] == 1   # the 3 % one did not converge
    assert bench.gap_stats([{"objective": 1.0, "reference": None, "converged": True}]) is None


def test_bench_reports_the_gap_to_the_reference():
    report = cold_solves(n=1, seed=12345, distribution=ProblemDistribution(), settings=ScvxSettings())
    (row,) = report["rows"]
    assert row["thrust_to_weight"] >= bench.CAPABLE_THRUST_TO_WEIGHT and row["converged"] and row["feasible"]
    assert abs(row["objective"] / row["reference"] - 1) <= bench.GAP_GOAL_PERCENT / 100
    text = bench.format_report(report)
    assert "gap to the reference" in text and "converged but > 1.0 % above: 0" in text
    json.dumps(report)


def test_solve_refuses_a_guess_with_reference(tmp_path, capsys):
    problem_path, guess_path = tmp_path / "problem.json", tmp_path / "guess.npy"
    problem_path.write_text(json.dumps(Problem().to_dict()))
    np.save(guess_path, np.zeros((Problem().K, 17)))
    assert cli.main(["solve", str(problem_path), "--reference", "--guess", str(guess_path)]) == 2
    assert "--reference" in capsys.readouterr().err


def test_bench_takes_the_backend_by_name(tmp_path, capsys):
    """``--backend`` replaces the settings' backend (an unknown name is refused by ScvxSettings)."""
    assert cli.main(["bench", "scvx", "--n", "1", "--backend", "no-such-solver", "--no-reference"]) == 2
    assert "backend" in capsys.readouterr().err
    out = tmp_path / "report.json"
    assert cli.main(["bench", "scvx", "--n", "1", "--backend", "cvxpy", "--no-reference", "--out", str(out)]) == 0
    report = json.loads(out.read_text())
    assert report["backend"] == "cvxpy" and report["rows"][0]["converged"]
    assert "backend cvxpy" in capsys.readouterr().out
