"""The keep-out projection of the denoised estimate (difftraj_ros.composition.keep_out_projection)."""

import numpy as np
import torch

from difftraj_ros.composition.keep_out_projection import KeepOutProjection, project_out_of_volumes
from difftraj_ros.core import layout as L
from difftraj_ros.vehicle.problem import KeepOut

TOWER = KeepOut((1.0, 1.0, 0.0), (0.5, 0.4, 3.0))


def batch(positions):
    z = torch.zeros((1, len(positions), L.CHANNELS), dtype=torch.float64)
    z[0, :, L.R] = torch.tensor(positions, dtype=torch.float64)
    return z


def test_nodes_inside_move_sideways_onto_the_inflated_section_and_keep_their_side():
    inside = [[1.2, 1.1, 1.0], [0.9, 0.95, 2.0], [1.0, 1.0, 0.5]]   # the last one on the axis
    z = project_out_of_volumes(batch(inside), [TOWER.center], [TOWER.semi_axes], margin=0.05)
    r = z[0, :, L.R].numpy()
    np.testing.assert_allclose(TOWER.level(r), 1.05, atol=1e-12)
    np.testing.assert_allclose(r[:, 2], np.array(inside)[:, 2])                     # heights unchanged
    assert np.all(np.sign(r[:2, :2] - 1.0) == np.sign(np.array(inside)[:2, :2] - 1.0))   # same side
    assert r[2, 0] > 1.0 and r[2, 1] == 1.0                                         # the axis: along x


def test_nodes_outside_and_other_channels_are_left_alone():
    z = batch([[3.0, 1.0, 1.0], [1.1, 1.0, 0.2]])
    z[..., L.V] = 0.7
    projected = project_out_of_volumes(z, [TOWER.center], [TOWER.semi_axes])
    np.testing.assert_array_equal(projected[0, 0].numpy(), z[0, 0].numpy())
    np.testing.assert_array_equal(projected[..., L.V].numpy(), z[..., L.V].numpy())
    assert abs(TOWER.level(projected[0, 1, L.R].numpy()) - 1.0) < 1e-12


class ScaledPipeline:
    """What the projection reads of a pipeline: the scaler's center and scale, and the device."""

    def __init__(self):
        rng = np.random.default_rng(0)
        self.scaler = type("Scaler", (), {"center": rng.normal(size=L.CHANNELS),
                                          "scale": rng.uniform(0.5, 2.0, size=L.CHANNELS)})()
        self.device = "cpu"


def test_the_projection_works_in_the_pipelines_scaled_space():
    pipeline = ScaledPipeline()
    physical = batch([[1.2, 1.1, 1.0], [3.0, 3.0, 1.0]]).float()
    center = torch.as_tensor(pipeline.scaler.center, dtype=torch.float32)
    scale = torch.as_tensor(pipeline.scaler.scale, dtype=torch.float32)
    x0 = (physical - center) / scale
    projected = KeepOutProjection(pipeline, [TOWER], margin=0.0)(x0) * scale + center
    assert abs(TOWER.level(projected[0, 0, L.R].double().numpy()) - 1.0) < 1e-5
    np.testing.assert_allclose(projected[0, 1].numpy(), physical[0, 1].numpy(), atol=1e-5)
    assert KeepOutProjection(pipeline, [])(x0) is x0
