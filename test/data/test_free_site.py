"""Free-site records: the divert, its Bellman tails and a nearby fixed site (difftraj_ros.data.free_site)."""

import json
from pathlib import Path

import numpy as np
import pytest

from difftraj_ros.core import layout as L
from difftraj_ros.core.validation import ConfigError, load_yaml
from difftraj_ros.data import dataset
from difftraj_ros.data.free_site import FreeSiteSettings, tail_problem
from difftraj_ros.scvx.solver import ScvxSettings, solve
from difftraj_ros.vehicle.distribution import ProblemDistribution
from difftraj_ros.vehicle.feasibility import final_error
from difftraj_ros.vehicle.problem import Problem

SEED = 0


@pytest.fixture(scope="module")
def free_site(tmp_path_factory):
    """Two free-site records with the planner's vehicle (config/dataset_free_site.yaml)."""
    distribution = load_yaml(ProblemDistribution, Path(__file__).resolve().parents[2] / "config"
                             / "dataset_free_site.yaml")
    path = tmp_path_factory.mktemp("data") / "fs"
    summary = dataset.generate(path, 2, SEED, workers=1, progress=False, distribution=distribution,
                               free_site=FreeSiteSettings(tails=2, near_sites=1))
    return path, summary


def test_records_hold_the_divert_its_tails_and_a_near_site(free_site):
    path, summary = free_site
    manifest = json.loads((path / dataset.MANIFEST).read_text())
    assert manifest["mode"] == "free-site" and manifest["free_site"]["tails"] == 2
    records = [json.loads(line) for line in (path / dataset.RECORDS).read_text().splitlines()]
    converged = [r for r in records if r["converged"]]
    assert converged, "no divert converged"
    for record in converged:
        divert = Problem.from_dict(record["problem"])
        assert divert.landing_site is None and divert.glideslope_deg == 30.0
        trajectory = np.array(record["trajectory"])
        assert final_error(divert, trajectory, record["t_f"]) < 1e-3   # the nonlinear model lands
        assert len(record["tails"]) == 2 and len(record["near_sites"]) == 1
        for tail in record["tails"]:
            start = Problem.from_dict(tail["problem"])
            assert 0.0 < tail["elapsed"] < record["t_f"] and start.r0[2] < divert.r0[2]   # an in-flight state
            if tail["converged"]:   # Bellman: the rest of a minimum-time plan is (nearly) optimal from there
                assert tail["t_f"] == pytest.approx(record["t_f"] - tail["elapsed"], rel=0.05)
        near = record["near_sites"][0]
        site = np.array(Problem.from_dict(near["problem"]).landing_site)
        assert np.linalg.norm(site - trajectory[-1, L.R_XY]) <= 1.5 + 1e-9
        if near["converged"]:
            np.testing.assert_allclose(np.array(near["trajectory"])[-1, L.R_XY], site, atol=1e-6)


def test_training_solves_show_or_hide_the_site_as_the_data_says(free_site):
    path, _ = free_site
    solves = dataset.load_free_site(path)
    hidden = [(params, trajectory) for params, trajectory, given in solves if not given]
    given = [(params, trajectory) for params, trajectory, given in solves if given]
    assert hidden and len(given) == len(hidden)   # every solve both ways: near sites also site-hidden
    assert all(params["landing_site"] is None for params, _ in hidden)
    for params, trajectory in given:
        np.testing.assert_allclose(params["landing_site"], trajectory[-1, L.R_XY], atol=1e-6)


def test_a_free_site_run_does_not_resume_a_fixed_site_dataset(free_site, tmp_path):
    path = tmp_path / "fixed"
    dataset.generate(path, 1, SEED, workers=1, progress=False)
    with pytest.raises(ConfigError, match="mode"):
        dataset.generate(path, 1, SEED, workers=1, progress=False, free_site=FreeSiteSettings())
    with pytest.raises(ConfigError, match="not a free-site dataset"):
        dataset.load_free_site(path)


def test_a_tail_starts_on_the_divert():
    problem = Problem(landing_site=None, glideslope_deg=30.0)
    solution = solve(problem, settings=ScvxSettings())
    assert solution.converged
    tail, guess, left = tail_problem(problem, solution.trajectory, solution.t_f, 0.4 * solution.t_f)
    assert left == pytest.approx(0.6 * solution.t_f)
    np.testing.assert_allclose(tail.x0[L.R], guess[0, L.R])
    assert tail.landing_site is None and tail.m_wet < problem.m_wet


def test_settings_are_validated():
    with pytest.raises(ConfigError, match="tails"):
        FreeSiteSettings(tails=-1)
    with pytest.raises(ConfigError, match="tail_fractions"):
        FreeSiteSettings(tail_fractions=(0.5, 0.95))
