"""The 2-D homotopy example: obstacle check, class labelling, convex program, both models, tiny run."""

import json

import numpy as np
import pytest
import torch

from difftraj_ros.studies import homotopy, homotopy_models
from difftraj_ros.studies import homotopy_problem as H

P = H.PROBLEM


def polyline(points, nodes=P.nodes):
    """Piecewise-linear path through ``points`` resampled to ``nodes`` positions, shape (1, nodes, 2)."""
    points = np.asarray(points, float)
    s = np.linspace(0, len(points) - 1, nodes)
    return np.stack([np.interp(s, np.arange(len(points)), points[:, i]) for i in range(2)], axis=1)[None]


def test_straight_line_through_obstacle_crosses():
    assert H.crosses_obstacle(polyline([(0.0, 3.5), (0.0, 0.0)])).tolist() == [True]


def test_segment_through_obstacle_crosses_with_nodes_outside():
    path = np.array([[[-1.0, 1.5], [1.0, 1.5]]])     # both nodes outside, the segment cuts the center
    assert np.linalg.norm(path[0] - P.center, axis=1).min() > P.radius
    assert H.crosses_obstacle(path).tolist() == [True]


def test_clear_path_does_not_cross():
    assert H.crosses_obstacle(polyline([(-1.0, 3.5), (-1.0, 1.5), (0.0, 0.0)])).tolist() == [False]


def test_homotopy_labels_left_and_right():
    left = polyline([(0.3, 3.5), (-1.0, 1.5), (0.0, 0.0)])
    right = polyline([(-0.3, 3.5), (1.0, 1.5), (0.0, 0.0)])
    assert H.homotopy_labels(np.concatenate([left, right])).tolist() == [0, 1]


@pytest.mark.parametrize("side", H.CLASSES)
def test_class_program_is_feasible_and_collision_free(side):
    start = np.array([0.2, 3.5, 0.1, -0.1])
    traj, cost = H.ClassProgram().solve(start, side)
    assert np.isfinite(cost)
    p, v, T = traj[:, :2], traj[:, 2:4], traj[:, 4:]
    a, dt = T + [0.0, -P.gravity], P.dt
    np.testing.assert_allclose(traj[0, :4], start, atol=1e-6)
    np.testing.assert_allclose(traj[-1, :4], 0.0, atol=1e-6)
    np.testing.assert_allclose(v[1:], v[:-1] + dt / 2 * (a[:-1] + a[1:]), atol=1e-6)
    np.testing.assert_allclose(p[1:], p[:-1] + dt / 2 * (v[:-1] + v[1:]), atol=1e-6)
    assert np.linalg.norm(T, axis=1).max() <= P.max_thrust + 1e-6
    assert H.penetration(p[None])[0] <= -P.margin + 1e-6     # clears the obstacle by the margin
    assert H.homotopy_labels(p[None])[0] == H.CLASSES.index(side)


def test_penetration_is_depth_inside_and_infinite_for_nan():
    inside = polyline([(0.0, 3.5), (0.0, 0.0)])                       # through the center
    assert H.penetration(inside)[0] == pytest.approx(P.radius)
    bad = inside.copy()
    bad[0, 3, 0] = np.nan
    assert H.penetration(bad)[0] == np.inf and H.crosses_obstacle(bad)[0]


def test_boundary_starts_have_the_closest_class_costs():
    starts, trajectories, labels, costs = H.boundary_starts(3, np.random.default_rng(0), pool=4)
    pool = H.sample_starts(12, np.random.default_rng(0))
    pool_costs = H.build_dataset(pool)[2]
    gap = np.abs(pool_costs[:, 0] - pool_costs[:, 1]) / pool_costs.min(axis=1)
    assert np.sort(np.abs(costs[:, 0] - costs[:, 1]) / costs.min(axis=1)) == pytest.approx(np.sort(gap)[:3])
    assert trajectories.shape == (3, P.nodes, H.CHANNELS) and labels.shape == (3,)


def test_dnn_step_lowers_loss_on_fixed_batch():
    torch.manual_seed(0)
    model = homotopy_models.make_dnn(nodes=4, hidden=16)
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-2)
    inputs, targets = torch.randn(8, H.STATE), torch.randn(8, 4 * H.CHANNELS)
    first = homotopy_models.dnn_step(model, optimizer, inputs, targets)
    for _ in range(20):
        last = homotopy_models.dnn_step(model, optimizer, inputs, targets)
    assert last < first


def tiny_trajectories(count=8):
    starts = H.sample_starts(count, np.random.default_rng(0))
    return starts, H.build_dataset(starts)[0]


class TrueV(torch.nn.Module):
    """A stand-in network that returns the true ``v`` whatever its input."""

    def __init__(self, v):
        super().__init__()
        self.v = v

    def forward(self, x, t, cond):
        return self.v


def test_v_parameterization_gives_exact_eps():
    """With the network replaced by the true v, ε̂ is the drawn noise at every level, the top included."""
    starts, trajectories = tiny_trajectories()
    model = homotopy_models.StartDiffusion(trajectories, starts, diffusion_steps=100)
    x0 = torch.tensor(model.scaler.scale(trajectories), dtype=torch.float32)
    noise = torch.randn(x0.shape, generator=torch.Generator().manual_seed(0))
    for t in (0, 50, model.schedule.sampling_start):
        steps = torch.full((len(x0),), t)
        a, s = model._levels(steps)
        model.network = TrueV(a * noise - s * x0)
        torch.testing.assert_close(model.eps(a * x0 + s * noise, t, None), noise, atol=1e-4, rtol=0)
        assert float(model.loss(x0, steps, noise, None)) < 1e-10


@pytest.mark.parametrize("sampler", ["ddpm", "ddim"])
def test_sampled_start_and_landing_are_exact(sampler):
    starts, trajectories = tiny_trajectories()
    model = homotopy_models.train_diffusion(trajectories, starts, 2, diffusion_steps=10)
    out = homotopy_models.sample_diffusion(model, starts, sampler=sampler, sampling_steps=4)
    np.testing.assert_allclose(out[:, 0, :H.STATE], starts, atol=1e-5)
    np.testing.assert_allclose(out[:, -1, :H.STATE], 0.0, atol=1e-5)


def test_evaluate_homotopy_tiny(tmp_path):
    report = homotopy.evaluate_homotopy(seeds=(0, 1), n_train=16, n_test=4, n_boundary=3, out_dir=tmp_path,
                                        progress=False, dnn_steps=3, diffusion_train_steps=3, diffusion_steps=10,
                                        figure_samples=5)
    json.dumps(report)
    for name in homotopy.TEST_SETS:
        assert report["mean"][name]["optimizer"]["crossing_share"] == 0.0
        assert report["mean"][name]["optimizer"]["class_agreement"] == 1.0
        assert 0.0 <= report["mean"][name]["diffusion"]["crossing_share"] <= 1.0
    assert [row["seed"] for row in report["per_seed"]] == [0, 1]
    for figure in ("homotopy.png", "homotopy_samples.png"):
        assert (tmp_path / figure).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "crosses obstacle" in homotopy.format_homotopy_report(report)


def test_seeds_trained_in_worker_processes_give_the_same_report(tmp_path):
    tiny = dict(seeds=(0, 1), n_train=16, n_test=4, n_boundary=3, progress=False, dnn_steps=3,
                diffusion_train_steps=3, diffusion_steps=10, figure_samples=5)
    alone = homotopy.evaluate_homotopy(**tiny)
    pooled = homotopy.evaluate_homotopy(**tiny, workers=2, out_dir=tmp_path)
    for a, b in zip(alone["per_seed"], pooled["per_seed"]):
        assert a["seed"] == b["seed"]
        for name in homotopy.TEST_SETS:
            assert a[name] == b[name]
    assert (tmp_path / "homotopy_samples.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
