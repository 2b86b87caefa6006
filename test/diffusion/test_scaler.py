"""Robust scaling per channel and per node (difftraj_ros.diffusion.scaler), and a per-node model end to end."""

import dataclasses

import numpy as np
import pytest

from difftraj_ros.composition.composed import ComposedSampler
from difftraj_ros.composition.inpainting import Inpainting
from difftraj_ros.diffusion.pipeline import TrajectoryPipeline
from difftraj_ros.diffusion.scaler import NODE_FLOOR, RobustScaler
from difftraj_ros.diffusion.training import TrainConfig, Trainer


def _data(seed=0):
    """``(200, 6, 3)``: channel 0 spreads at every node but the pinned last one, channel 1 is constant,
    channel 2 shrinks to 1 % of its spread at node 4."""
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(200, 6, 3))
    x[:, -1, 0] = 2.0
    x[:, :, 1] = 5.0
    x[:, 4, 2] *= 0.01
    return x


def test_per_channel_scaling_pools_the_nodes():
    data = _data()
    scaler = RobustScaler.fit(data)
    assert scaler.center.shape == (3,) and not scaler.per_node
    q25, q75 = np.percentile(data.reshape(-1, 3), [25, 75], axis=0)
    np.testing.assert_allclose(scaler.scale[[0, 2]], (q75 - q25)[[0, 2]])
    assert scaler.scale[1] == 1.0 and np.array_equal(scaler.unit, scaler.scale)


def test_per_node_scaling_gives_each_entry_unit_spread_and_floors_pinned_entries():
    data = _data()
    scaler = RobustScaler.fit(data, per_node=True)
    assert scaler.center.shape == scaler.scale.shape == (6, 3) and scaler.per_node
    scaled = scaler.transform(data)
    q25, q75 = np.percentile(scaled[:, :-1, 0], [25, 75], axis=0)
    np.testing.assert_allclose(q75 - q25, 1.0, atol=1e-9)
    q25, q75 = np.percentile(scaled[:, 4, 2], [25, 75])
    assert q75 - q25 == pytest.approx(1.0)       # 100x finer than per channel
    assert scaler.scale[-1, 0] == pytest.approx(NODE_FLOOR * scaler.unit[0])
    assert np.all(scaled[:, -1, 0] == 0.0) and np.all(scaled[:, :, 1] == 0.0)
    np.testing.assert_allclose(scaler.inverse_transform(scaled), data, atol=1e-12)
    np.testing.assert_allclose(scaler.unit, RobustScaler.fit(data).scale)
    center, scale = scaler.entries([4, 0], [2, 1])
    np.testing.assert_array_equal(center, scaler.center[[4, 0], [2, 1]])
    np.testing.assert_array_equal(scale, scaler.scale[[4, 0], [2, 1]])


def test_scaler_round_trips_through_its_dict_and_refuses_bad_shapes():
    scaler = RobustScaler.fit(_data(), per_node=True)
    again = RobustScaler.from_dict(scaler.to_dict())
    for name in ("center", "scale", "unit"):
        np.testing.assert_array_equal(getattr(again, name), getattr(scaler, name))
    with pytest.raises(ValueError, match="shape"):
        RobustScaler(np.zeros((6, 3)), np.ones(3))
    with pytest.raises(ValueError, match="unit"):
        RobustScaler(np.zeros((6, 3)), np.ones((6, 3)), np.ones(2))
    with pytest.raises(ValueError, match="positive"):
        RobustScaler(np.zeros((6, 3)), np.zeros((6, 3)), np.ones(3))
    with pytest.raises(ValueError, match=r"\(N, K, C\)"):
        RobustScaler.fit(np.zeros((10, 3)), per_node=True)


def test_a_per_node_model_trains_loads_and_inpaints_exactly(solved_trajectories, tmp_path):
    from conftest import TINY_TRAIN_CONFIG

    out = tmp_path / "per_node.pt"
    config = dataclasses.replace(TrainConfig(**TINY_TRAIN_CONFIG), scaling="per_node", steps=5)
    Trainer(config, solved_trajectories, out).run(progress=False)
    pipeline = TrajectoryPipeline.from_file(out, device="cpu")
    assert pipeline.scaler.per_node and pipeline.scaler.center.shape == (pipeline.horizon, 17)
    constraints = Inpainting.initial_state(solved_trajectories[0, 0, :14], pipeline.horizon).merged(
        Inpainting.from_entries([{"node": 10, "channel": "r_z", "value": 1.25}], pipeline.horizon))
    samples = ComposedSampler(pipeline, inpainting=constraints).sample(4, steps=4, seed=0)
    assert samples.shape == (4, pipeline.horizon, 17) and np.all(np.isfinite(samples))
    assert constraints.max_error(samples) == 0.0
