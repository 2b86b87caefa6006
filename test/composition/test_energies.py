import math

import numpy as np
import pytest
import torch

from difftraj_ros.composition import energies
from difftraj_ros.core import layout as L


def trajectory(positions, thrust=(0.0, 0.0, 2.0), masses=None):
    """A (1, K, 17) batch with the given (K, 3) positions."""
    positions = np.asarray(positions, float)
    z = np.zeros((1, len(positions), L.CHANNELS))
    z[0, :, L.R] = positions
    z[0, :, L.Q] = [1.0, 0.0, 0.0, 0.0]
    z[0, :, L.T] = thrust
    z[0, :, L.M] = masses if masses is not None else np.linspace(2.0, 1.8, len(positions))
    return torch.tensor(z, dtype=torch.float64, requires_grad=True)


def test_glideslope_violation_matches_hand_values():
    # Landing at (1, 1, 0); node 0 is 4 lateral and 2 up from it; node 1 is 1 lateral and 4 up.
    z = trajectory([[5.0, 1.0, 2.0], [1.0, 2.0, 4.0], [1.0, 1.0, 0.0]])
    tan = math.tan(math.radians(30.0))
    expected = [math.log1p(math.exp(tan * 4.0 - 2.0)), math.log1p(math.exp(tan * 1.0 - 4.0)),
                # the landing node itself: lateral distance is the smoothing floor √NORM_EPS
                math.log1p(math.exp(tan * math.sqrt(energies.NORM_EPS)))]
    violation = energies.glideslope_violation(z, 30.0)
    np.testing.assert_allclose(violation.detach().numpy()[0], expected, rtol=1e-6)
    energy = energies.glideslope_energy(z, 30.0, penalty=2.0)
    assert float(energy.detach()) == pytest.approx(-2.0 * sum(v * v for v in expected), rel=1e-6)
    # Hard segment check: node 0 (26.6° above the horizontal < 30°) violates, node 1 (76°) does not.
    assert energies.glideslope_violated(z.detach(), 30.0).tolist() == [[True, False]]


def test_the_glideslope_energy_gradient_matches_finite_differences(rng):
    z0 = trajectory(rng.normal(size=(6, 3)) + [0, 0, 3], thrust=(0.3, -0.2, 2.5))
    z0.data[0, :, L.T] += torch.tensor(rng.normal(size=(6, 3)) * 2)

    def energy(z):
        return energies.glideslope_energy(z, 25.0, penalty=3.0)

    (grad,) = torch.autograd.grad(energy(z0).sum(), z0)
    z = z0.detach()
    h = 1e-6
    for k, c in [(0, 0), (0, 2), (3, 1), (5, 2), (2, 14), (4, 16), (0, 13), (5, 13)]:
        dz = torch.zeros_like(z)
        dz[0, k, c] = h
        fd = (energy(z + dz) - energy(z - dz)) / (2 * h)
        assert float(grad[0, k, c]) == pytest.approx(float(fd), rel=1e-5, abs=1e-8)


def test_bad_glideslope_angle_is_rejected():
    with pytest.raises(ValueError, match="glideslope"):
        energies.glideslope_violation(trajectory([[0, 0, 1], [0, 0, 0]]), 95.0)
