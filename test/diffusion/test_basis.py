"""The smooth spline basis of the state channels (difftraj_ros.diffusion.basis)."""

import numpy as np
import pytest
import torch

from difftraj_ros.core import layout as L
from difftraj_ros.diffusion.basis import SplineBasis, bspline_matrix

POINTS = (6, 10, 12, 12, 6)


def test_the_basis_is_a_partition_of_unity_that_interpolates_its_ends():
    basis = bspline_matrix(20, 8, 3)
    np.testing.assert_allclose(basis.sum(axis=1), 1.0, atol=1e-12)
    assert np.all(basis >= 0)
    np.testing.assert_allclose(basis[0], np.eye(8)[0])
    np.testing.assert_allclose(basis[-1], np.eye(8)[-1])


def test_cubics_lie_in_the_span():
    """Clamped cubic splines reproduce every cubic polynomial, so a smooth descent profile survives."""
    u = np.linspace(0.0, 1.0, 20)
    x = torch.zeros(1, 20, 17, dtype=torch.float64)
    x[0, :, :L.STATE_DIM] = torch.as_tensor(np.stack([1 + 2 * u - 3 * u ** 2 + 0.5 * u ** 3] * L.STATE_DIM, -1))
    torch.testing.assert_close(SplineBasis(20, POINTS).project(x), x)


def test_projection_is_idempotent_smooths_noise_and_keeps_the_thrust():
    basis = SplineBasis(20, POINTS)
    x = torch.randn(4, 20, 17, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    y = basis.project(x)
    torch.testing.assert_close(basis.project(y), y)
    assert torch.equal(y[..., L.T], x[..., L.T])
    second = (y[:, 2:, L.R] - 2 * y[:, 1:-1, L.R] + y[:, :-2, L.R]).square().sum()
    assert second < 0.1 * (x[:, 2:, L.R] - 2 * x[:, 1:-1, L.R] + x[:, :-2, L.R]).square().sum()


@pytest.mark.parametrize("per_sample", [False, True])
def test_known_entries_are_exact_and_the_rest_stays_in_the_span(per_sample):
    basis = SplineBasis(20, POINTS)
    x = torch.randn(3, 20, 17, dtype=torch.float64, generator=torch.Generator().manual_seed(1))
    mask = torch.zeros(20, 17, dtype=torch.bool)
    mask[0, L.STATE] = True
    mask[-1, L.TOUCHDOWN] = True
    mask[9, L.R_Z] = True   # a waypoint's altitude
    if per_sample:
        mask = torch.stack([mask, torch.zeros_like(mask), mask])
    y = basis.project_known(x, mask)
    full = torch.broadcast_to(mask, x.shape)
    torch.testing.assert_close(y[full], x[full])
    torch.testing.assert_close(basis.project(y), y)


def test_bad_bases_are_refused():
    with pytest.raises(ValueError, match="control points"):
        SplineBasis(20, (6, 10, 12))
    with pytest.raises(ValueError, match="degree"):
        SplineBasis(20, (3, 10, 12, 12, 6))   # 3 points cannot carry a cubic
    with pytest.raises(ValueError, match="horizon"):
        SplineBasis(20, (6, 10, 24, 12, 6))
