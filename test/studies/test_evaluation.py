"""Distribution evaluation: channel statistics, physical-consistency checks, report and figures."""

import json

import numpy as np
import pytest

from difftraj_ros.core import layout as L
from difftraj_ros.diffusion.conditioning import condition_vector
from difftraj_ros.diffusion.model import build_model
from difftraj_ros.diffusion.pipeline import TrajectoryPipeline
from difftraj_ros.diffusion.scaler import RobustScaler
from difftraj_ros.diffusion.schedule import NoiseSchedule
from difftraj_ros.planning.inpainting import boundary_inpainting
from difftraj_ros.studies import evaluation

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
K = 20


@pytest.fixture(scope="module")
def tiny_pipeline(tiny_model_file):
    return TrajectoryPipeline.from_file(tiny_model_file, device="cpu")


def gaussian_trajectories(rng, n=400):
    """``(n, K, 17)`` with node-dependent mean and unit-order spread."""
    return np.linspace(0.0, 1.0, K)[None, :, None] + rng.normal(size=(n, K, L.CHANNELS))


def test_identical_sets_have_no_mean_difference_and_unit_std_ratio(rng):
    data = gaussian_trajectories(rng)
    rows = evaluation.channel_statistics(data, data, np.full(L.CHANNELS, 0.5))
    assert [row["channel"] for row in rows] == list(L.CHANNEL_NAMES)
    for row in rows:
        assert row["mean_diff_iqr"] == 0.0
        assert row["std_ratio_min"] == pytest.approx(1.0) and row["std_ratio_max"] == pytest.approx(1.0)
        assert row["pinned_nodes"] == 0 and row["passes"] is True


def test_shift_spread_pinned_and_degenerate_channels_are_reported(rng):
    reference = gaussian_trajectories(rng)
    scale = np.full(L.CHANNELS, 2.0)
    samples = reference.copy()
    v_y = L.channel_index("v_y")
    samples[:, 7, v_y] += 0.2 * scale[v_y]
    m = L.CHANNEL_NAMES.index("m")
    samples[:, :, m] = reference[:, :, m].mean(axis=0) + 1.5 * (reference[:, :, m] - reference[:, :, m].mean(axis=0))
    r_z = L.channel_index("r_z")
    reference[:, -1, r_z] = samples[:, -1, r_z] = 0.0         # pinned terminal node
    w_z = L.channel_index("w_z")
    reference[:, :, w_z], samples[:, :, w_z], scale[w_z] = 0.0, 0.01, 1.0   # fallback scale, no spread

    rows = evaluation.channel_statistics(samples, reference, scale)

    assert rows[v_y]["mean_diff_iqr"] == pytest.approx(0.2) and rows[v_y]["worst_node"] == 7
    assert rows[v_y]["passes_mean"] is False and rows[v_y]["passes"] is False
    assert rows[m]["std_ratio_min"] == pytest.approx(1.5) and rows[m]["passes_std"] is False
    assert rows[r_z]["pinned_nodes"] == 1 and rows[r_z]["passes"] is True
    assert rows[w_z]["degenerate"] and rows[w_z]["std_ratio_max"] is None and rows[w_z]["passes"] is None
    failing = {row["channel"] for row in rows if row["passes"] is False}
    assert failing == {"v_y", "m"}


def test_dynamics_defect_is_tiny_for_solutions_and_large_when_perturbed(solved_trajectories):
    scale = RobustScaler.fit(solved_trajectories).scale
    exact = evaluation.dynamics_defect(solved_trajectories, scale)
    assert exact.valid.all() and exact.max.max() < 1e-3 and np.all(exact.rms <= exact.max)
    assert np.all(np.abs(exact.t_f / exact.t_f_estimate - 1.0) < 0.05)

    perturbed = solved_trajectories.copy()
    perturbed[:, 5:15, :L.STATE_DIM] += 0.05 * scale[:L.STATE_DIM] * np.random.default_rng(0).normal(
        size=(len(perturbed), 10, L.STATE_DIM))
    assert evaluation.dynamics_defect(perturbed, scale).max.min() > 1e-2


def test_dynamics_defect_counts_trajectories_without_a_final_time(solved_trajectories):
    still = solved_trajectories[:1].copy()
    still[:, :, L.R] = still[:1, :1, L.R]                    # never moves: no t_f
    defect = evaluation.dynamics_defect(np.concatenate([still, solved_trajectories[:1]]), np.ones(L.CHANNELS))
    assert defect.valid.tolist() == [False, True] and defect.failures == 1 and np.isnan(defect.max[0])


def test_quaternion_norm_error_and_mass_monotonicity():
    z = np.zeros((3, K, L.CHANNELS))
    z[..., 6] = 1.0
    z[1, 4, L.Q] = [0.0, 0.0, 1.1, 0.0]
    z[2, 9, L.Q] = [0.6, 0.0, 0.0, 0.0]
    np.testing.assert_allclose(evaluation.quaternion_norm_error(z), [0.0, 0.1, 0.4])

    z[..., L.M] = np.linspace(3.0, 2.5, K)
    z[1, 10, L.M] = z[1, 9, L.M] + 10 * evaluation.MASS_INCREASE_TOL
    z[2, 10, L.M] = z[2, 9, L.M] + 0.5 * evaluation.MASS_INCREASE_TOL
    assert evaluation.mass_nonincreasing(z).tolist() == [True, False, True]


def test_record_energies_at_three_steps(tiny_pipeline):
    records = evaluation.record_energies(tiny_pipeline, n=4, seed=1, steps=5)
    assert [r.role for r in records] == ["noise", "middle", "sample"]
    visited = tiny_pipeline.schedule.timesteps(5)
    middle = min(visited, key=lambda t: abs(t - (tiny_pipeline.schedule.train_steps - 1) / 2))
    assert [r.step for r in records] == [visited[0], middle, 0]
    for record in records:
        assert record.trajectories.shape == record.negative_energy.shape == (4, K, L.CHANNELS)
        assert np.all(np.isfinite(record.negative_energy)) and np.all(record.negative_energy <= 0)


def test_record_energies_needs_an_energy_model(tiny_pipeline):
    eps_model = build_model(parameterization="eps", widths=(8, 16), time_dim=16)
    pipeline = TrajectoryPipeline(eps_model, tiny_pipeline.scaler, NoiseSchedule(50))
    with pytest.raises(TypeError, match="no energy"):
        evaluation.record_energies(pipeline, n=2, steps=2)


def test_evaluate_distribution_writes_report_and_figures(tiny_pipeline, solved_trajectories, tmp_path):
    report = evaluation.evaluate_distribution(tiny_pipeline, solved_trajectories, n=16, steps=5, out_dir=tmp_path,
                                              energy_samples=4)

    assert report["n_samples"] == 16 and report["n_reference"] == len(solved_trajectories) and report["steps"] == 5
    assert json.loads((tmp_path / "report.json").read_text()) == json.loads(json.dumps(report, allow_nan=False))
    assert report["defect"]["reference"]["failures"] == 0
    assert report["defect"]["reference"]["max"]["max"] < 1e-3
    assert report["mass_nonincreasing"]["reference"] == 1.0
    assert [e["role"] for e in report["energy"]] == ["noise", "middle", "sample"]
    expected = {"trajectories_3d.png", "negative_energy.png"} | {
        f"channels_{group}.png" for group, _ in evaluation.figures.CHANNEL_GROUPS}
    assert set(report["figures"]) == expected
    for name in expected:
        assert (tmp_path / name).read_bytes()[:8] == PNG_MAGIC

    text = evaluation.format_distribution_report(report)
    assert all(name in text for name in L.CHANNEL_NAMES)
    assert "dynamics defect" in text and "mass non-increasing" in text


def test_the_planner_view_inpaints_each_samples_ends_from_its_reference(planner_pipeline, sampled_solutions):
    """Site hidden, node 0 and the touchdown from each reference, the inner nodes judged."""
    problems = [problem for problem, _ in sampled_solutions.values()]
    reference = np.stack([solution.trajectory for _, solution in sampled_solutions.values()])
    conditions = np.stack([condition_vector(problem) for problem in problems])
    ends = boundary_inpainting(reference[0, 0, :L.STATE_DIM], reference[0, -1], reference.shape[1], site=False)
    fixed = set(zip(ends.nodes, ends.channels))
    last = reference.shape[1] - 1
    assert fixed == {(0, c) for c in range(L.STATE_DIM)} | {(last, c) for c in range(2, 13)}   # the site free
    report = evaluation.evaluate_distribution(planner_pipeline, reference, n=len(reference), steps=4,
                                              conditions=conditions, use_site=False, planner_view=True,
                                              energy_samples=0)
    assert report["n_samples"] == len(reference) and report["steps"] == 4
    assert all(1 <= row["worst_node"] <= last - 1 for row in report["channels"])   # inner nodes
    assert report["paired_error_iqr"] is not None
