"""The 2-D homotopy example: obstacle check, class labelling, convex program, DNN step, tiny run."""

import json

import numpy as np
import pytest
import torch

from difftraj_ros.studies import homotopy as H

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
    assert not H.crosses_obstacle(p[None])[0]
    assert H.homotopy_labels(p[None])[0] == H.CLASSES.index(side)


def test_dnn_step_lowers_loss_on_fixed_batch():
    torch.manual_seed(0)
    model = H.make_dnn(nodes=4, hidden=16)
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-2)
    inputs, targets = torch.randn(8, H.STATE), torch.randn(8, 4 * H.CHANNELS)
    first = H.dnn_step(model, optimizer, inputs, targets)
    for _ in range(20):
        last = H.dnn_step(model, optimizer, inputs, targets)
    assert last < first


def tiny_trajectories(count=8):
    starts = H.sample_starts(count, np.random.default_rng(0))
    return starts, H.build_dataset(starts)[0]


@pytest.mark.parametrize("options", [{"resample": 3, "jump": 2}, {"reconstruction_weight": 2.0}])
def test_sampled_start_and_landing_are_exact(options):
    starts, trajectories = tiny_trajectories()
    model, schedule, scaler = H.train_diffusion(trajectories, 2, diffusion_steps=10)
    out = H.sample_diffusion(model, schedule, scaler, starts, **options)
    np.testing.assert_allclose(out[:, 0, :H.STATE], starts, atol=1e-5)
    np.testing.assert_allclose(out[:, -1, :H.STATE], 0.0, atol=1e-5)


def test_ema_decay_zero_is_the_last_weights_and_one_the_initial():
    _, trajectories = tiny_trajectories()
    last = H.train_diffusion(trajectories, 3, diffusion_steps=10)[0].state_dict()
    copied = H.train_diffusion(trajectories, 3, diffusion_steps=10, ema_decay=0.0)[0].state_dict()
    frozen = H.train_diffusion(trajectories, 3, diffusion_steps=10, ema_decay=1.0)[0].state_dict()
    initial = H.train_diffusion(trajectories, 0, diffusion_steps=10)[0].state_dict()
    assert all(torch.equal(last[k], copied[k]) for k in last)
    assert all(torch.equal(initial[k], frozen[k]) for k in initial)
    assert not all(torch.equal(last[k], initial[k]) for k in last)


def test_evaluate_homotopy_tiny(tmp_path):
    report = H.evaluate_homotopy(n_train=16, n_test=4, out_dir=tmp_path, progress=False, dnn_steps=3,
                                 diffusion_train_steps=3, diffusion_steps=10, resample=2, jump=3, ema_decay=0.9)
    json.dumps(report)
    assert report["optimizer"]["crossing_share"] == 0.0
    assert 0.0 <= report["diffusion"]["crossing_share"] <= 1.0
    assert (tmp_path / "homotopy.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "crosses obstacle" in H.format_homotopy_report(report)
