"""Closed-form projections of the denoised estimate (difftraj_ros.composition.projection)."""

import math

import numpy as np
import pytest
import torch

from difftraj_ros.composition.composed import ComposedSampler
from difftraj_ros.composition.energies import glideslope_violated
from difftraj_ros.composition.inpainting import Inpainting
from difftraj_ros.composition.projection import DenoisedProjection, project_glideslope, project_site, project_thrust
from difftraj_ros.core import layout as L
from difftraj_ros.diffusion.pipeline import TrajectoryPipeline


def random_trajectories(count=64):
    z = torch.randn(count, 20, 17, dtype=torch.float64)
    z[:, :, 2] += 1.0
    return z


@pytest.mark.parametrize("deg", [10.0, 30.0, 60.0])
def test_glideslope_projection_is_onto_the_cone_nearest_and_idempotent(deg):
    z = random_trajectories()
    p = project_glideslope(z, deg)
    relative = p[:, :-1, L.R] - p[:, -1:, L.R]
    tan = math.tan(math.radians(deg))
    assert float((tan * torch.linalg.vector_norm(relative[..., :2], dim=-1) - relative[..., 2]).max()) < 1e-12
    torch.testing.assert_close(project_glideslope(p, deg), p)
    inside = ~glideslope_violated(z, deg)
    torch.testing.assert_close(p[:, :-1][inside], z[:, :-1][inside])
    torch.testing.assert_close(p[:, -1], z[:, -1])
    # Nearest: no random point of the cone is closer than the projection.
    d = (z[:, :-1, L.R] - z[:, -1:, L.R])
    distance = torch.linalg.vector_norm(p[:, :-1, L.R] - z[:, :-1, L.R], dim=-1)
    for _ in range(20):
        height = torch.rand(d.shape[:-1], dtype=torch.float64) * 4.0
        angle = torch.rand(d.shape[:-1], dtype=torch.float64) * 2 * math.pi
        radius = torch.rand(d.shape[:-1], dtype=torch.float64) * height / tan
        point = torch.stack([radius * torch.cos(angle), radius * torch.sin(angle), height], dim=-1)
        assert bool((torch.linalg.vector_norm(point - d, dim=-1) >= distance - 1e-9).all())


def test_thrust_projection_clips_the_norm_and_keeps_the_direction():
    z = random_trajectories()
    p = project_thrust(z, 0.6, 1.2)
    norm = torch.linalg.vector_norm(p[..., L.T], dim=-1)
    assert float(norm.min()) >= 0.6 - 1e-12 and float(norm.max()) <= 1.2 + 1e-12
    cosine = (p[..., L.T] * z[..., L.T]).sum(-1) / (norm * torch.linalg.vector_norm(z[..., L.T], dim=-1))
    torch.testing.assert_close(cosine, torch.ones_like(cosine))
    torch.testing.assert_close(p[..., :L.STATE_DIM], z[..., :L.STATE_DIM])


def test_projected_sampling_lands_inside_the_cone_and_keeps_the_inpainting(tiny_model_file):
    pipeline = TrajectoryPipeline.from_file(tiny_model_file, device="cpu")
    state = np.array([1.5, -1.0, 3.0, -0.3, -0.4, -0.8, 1, 0, 0, 0, 0.1, -0.1, 0, 4.0])
    inpainting = Inpainting.initial_state(state, 20)
    projection = DenoisedProjection(pipeline, glideslope_deg=30.0, thrust_bounds=(0.6, 1.2))
    z = ComposedSampler(pipeline, inpainting=inpainting, projection=projection).sample(16, steps=5, seed=0)
    assert inpainting.max_error(z) == 0.0
    # The last step's x̂_0 is the sample: inside the cone up to float32, node 0 excepted (it is inpainted).
    relative = torch.as_tensor(z[:, 1:-1, L.R] - z[:, -1:, L.R])
    excess = math.tan(math.radians(30.0)) * torch.linalg.vector_norm(relative[..., :2], dim=-1) - relative[..., 2]
    assert float(excess.max()) < 1e-3
    norm = np.linalg.norm(z[:, :, L.T], axis=-1)
    assert norm.min() > 0.6 - 1e-3 and norm.max() < 1.2 + 1e-3


def test_site_projection_lands_in_the_box_and_in_the_start_cone():
    z = random_trajectories()
    z[:, 0, L.R] = torch.tensor([1.0, -2.0, 2.0], dtype=torch.float64)
    z[:, -1, :2] = torch.rand(len(z), 2, dtype=torch.float64) * 16 - 8
    z[:, -1, L.R_Z] = 0.0
    box = (-4.0, 4.0, -4.0, 4.0)
    p = project_site(z, 30.0, box, height_factor=0.9)
    site = p[:, -1, :2]
    radius = 0.9 * 2.0 / math.tan(math.radians(30.0))
    assert float(torch.linalg.vector_norm(site - p[:, 0, :2], dim=-1).max()) <= radius + 1e-12
    assert float(site.abs().max()) <= 4.0 + 1e-12   # moved towards a start inside the box: stays inside
    unchanged = (z[:, -1, :2].abs().max(dim=1).values <= 4.0) & (
        torch.linalg.vector_norm(z[:, -1, :2] - z[:, 0, :2], dim=-1) <= radius)
    torch.testing.assert_close(site[unchanged], z[:, -1, :2][unchanged])
    torch.testing.assert_close(p[:, :-1], z[:, :-1])


def test_safe_site_steering_moves_unsafe_sites_towards_safe_ground_by_at_most_a_step():
    """A 3 x 4 grid (1 m cells from (0, 0)) safe only in its right column: a site on unsafe ground moves
    straight towards the nearest safe cell centre by at most ``step``, a site there stays, and nothing else moves."""
    from difftraj_ros.composition.projection import SafeSiteSteering

    class Unit:   # a pipeline whose scaler is the identity
        class scaler:
            center, scale = np.zeros(17), np.ones(17)
        device = "cpu"

    safe = np.zeros((3, 4), dtype=bool)
    safe[:, 3] = True
    steering = SafeSiteSteering(Unit, safe, origin=(0.0, 0.0), resolution=1.0, step=1.0)
    x0 = torch.randn(3, 20, 17, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    x0[:, -1, L.R_XY] = torch.tensor([[0.5, 1.5], [3.5, 0.5], [2.5, 1.5]], dtype=torch.float64)
    out = steering(x0)
    np.testing.assert_allclose(out[:, -1, L.R_XY].numpy(), [[1.5, 1.5], [3.5, 0.5], [3.5, 1.5]])
    torch.testing.assert_close(out[:, :-1], x0[:, :-1])
    with pytest.raises(ValueError, match="no safe cell"):
        SafeSiteSteering(Unit, np.zeros((2, 2), dtype=bool), (0.0, 0.0), 1.0, 1.0)
