"""Composed sampling around a model with a smooth basis (difftraj_ros.composition.composed)."""

import numpy as np
import torch

from difftraj_ros.composition.composed import ComposedSampler
from difftraj_ros.composition.inpainting import Inpainting
from difftraj_ros.core import layout as L
from difftraj_ros.core.risk_map import Ellipse, RiskMap
from difftraj_ros.diffusion.basis import SplineBasis
from difftraj_ros.diffusion.model import build_model
from difftraj_ros.diffusion.pipeline import TrajectoryPipeline
from difftraj_ros.diffusion.scaler import RobustScaler
from difftraj_ros.diffusion.schedule import NoiseSchedule

POINTS = [6, 10, 12, 12, 6]


def basis_pipeline():
    torch.manual_seed(0)
    model = build_model("mlp", "v", widths=(32, 32), time_dim=16, basis={"points": POINTS, "degree": 3}).eval()
    scaler = RobustScaler(np.linspace(-1.0, 1.0, 17), np.linspace(0.5, 2.0, 17))
    return TrajectoryPipeline(model, scaler, NoiseSchedule(1000), {"model": {"horizon": 20}})


def test_composed_samples_of_a_basis_model_are_splines_through_the_inpainted_entries():
    """Risk negation and inpainting act on the denoised estimate, yet every sample's state stays a spline
    (up to float32 rounding) and the inpainted entries are exact: the composition never leaves the basis."""
    pipeline = basis_pipeline()
    x0 = np.concatenate([[1.0, -1.0, 3.0, -0.3, -0.3, -0.8, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 3.0]])
    inpainting = Inpainting.initial_state(x0, 20)
    risk_map = RiskMap.from_obstacles([Ellipse(a=1.0, b=1.0, h=0.0, k=0.0, alpha=0.0)])
    samples = ComposedSampler(pipeline, risk_map=risk_map, inpainting=inpainting).sample(8, steps=4, seed=3)
    np.testing.assert_array_equal(samples[:, 0, L.STATE], np.broadcast_to(x0, (8, L.STATE_DIM)))
    scaled = torch.as_tensor(pipeline.to_scaled(samples), dtype=torch.float64)
    smooth = SplineBasis(20, POINTS).project(scaled)
    np.testing.assert_allclose(smooth.numpy(), scaled.numpy(), atol=1e-4)
