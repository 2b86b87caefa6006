"""Diffusion warm starts for SCvx: conditioned samples of one problem, ranked, the best returned.

The paper's use case (``difftraj solve PROBLEM.json --warm-start diffusion --samples N``, and the
planner's ``warm_start: diffusion``):

1. draw N samples of the model conditioned on the problem's parameters (``condition_vector``;
   an unconditioned model samples its prior), with node 0 inpainted to the initial state and
   node K−1 to the touchdown state (mass free) — exact equality constraints;
2. rank them by ``criterion``:

   - ``defect`` (default): the translational dynamics defect ``d`` of the sample, the max over
     nodes of ``|r_{k+1} − r_k − Δt (v_k + v_{k+1})/2|`` and ``|v_{k+1} − v_k − Δt (a_k + a_{k+1})/2|``
     with t_f fitted (``planning.defect.translational_defect``): the sample that is closest to
     dynamically feasible;
   - ``energy``: the model energy ``Ê_θ(x, 0 | c)``, i.e. the most likely sample;

3. return the best one (physical ``(K, 17)``) and the wall time spent making it.

:func:`numpy_guess` does the same with the distilled student in numpy
(:mod:`~difftraj_ros.diffusion.numpy_student`, ``eps_student.npz``, ``NUMPY_STEPS`` DDIM steps, by
defect), without torch: ``difftraj solve --warm-start diffusion``'s default (``cli/solve.py``).
This module imports torch only on the torch paths (:func:`candidates`, the ``energy`` ranking).
"""

import time

import numpy as np

from difftraj_ros.core.validation import ConfigError
from difftraj_ros.diffusion.conditioning import condition_vector
from difftraj_ros.planning.defect import translational_defect
from difftraj_ros.planning.inpainting import problem_inpainting

GUESS_CRITERIA = ("defect", "energy")
# DDIM steps per guess. Measured (evaluate warm-start --n 100, bundled model): best of 8 by defect
# with 10 steps took 7 SCvx iterations (cold 15) and a 0.26 s guess; with 20 steps 8 and 0.54 s.
GUESS_STEPS = 10
NUMPY_STEPS = 5   # the numpy student's DDIM steps in `solve --warm-start diffusion` (docs/sampling.md: 2-10 measured)


def problem_condition(pipeline, problem):
    """The problem's condition ``(20,)`` for a conditioned pipeline, None for an unconditioned one."""
    return condition_vector(problem) if pipeline.conditioned else None


def candidates(pipeline, problem, samples, seed=0, composition=None, steps=GUESS_STEPS):
    """``(samples, K, 17)`` boundary-inpainted samples conditioned on ``problem``."""
    from difftraj_ros.composition.composed import ComposedSampler

    inpainting = problem_inpainting(problem, pipeline.horizon, site=True)
    composed = ComposedSampler(pipeline, composition, inpainting=inpainting)
    return composed.sample(samples, seed=seed, steps=steps, condition=problem_condition(pipeline, problem))


def rank_samples(pipeline, samples, criterion="defect", condition=None, gravity=(0.0, 0.0, -1.0)):
    """Indices of ``samples (N, K, 17)`` from best to worst by ``criterion`` (module docstring);
    ``condition (20,)`` conditions the energy (None: the unconditional energy)."""
    if criterion not in GUESS_CRITERIA:
        raise ConfigError("criterion", f"unknown ranking {criterion!r}; expected one of {GUESS_CRITERIA}")
    if criterion == "defect":
        score = translational_defect(samples, gravity)
        return np.argsort(np.where(np.isfinite(score), score, np.inf), kind="stable")
    import torch

    with torch.no_grad():
        x = pipeline.to_scaled(samples)
        cond = pipeline.condition_input(condition, len(samples))
        energy = pipeline.model.energy(x, torch.zeros(len(samples), dtype=torch.long, device=x.device), cond)
    return np.argsort(energy.cpu().numpy(), kind="stable")


def diffusion_guess(pipeline, problem, samples=8, criterion="defect", seed=0, composition=None, steps=GUESS_STEPS):
    """``(guess (K, 17), seconds)``: the best of ``samples`` conditioned samples by ``criterion``."""
    if samples < 1:
        raise ConfigError("samples", f"must be >= 1, got {samples}")
    start = time.perf_counter()
    batch = candidates(pipeline, problem, samples, seed=seed, composition=composition, steps=steps)
    best = rank_samples(pipeline, batch, criterion, problem_condition(pipeline, problem), problem.g)[0]
    return batch[best], time.perf_counter() - start


def numpy_guess(student, problem, samples=8, steps=NUMPY_STEPS, seed=0):
    """``(guess (K, 17), seconds)``: the best by defect of ``samples`` samples of a
    :class:`~difftraj_ros.diffusion.numpy_student.NumpyStudent` conditioned on ``problem``, node 0
    and touchdown inpainted (as :func:`diffusion_guess`, without torch)."""
    if samples < 1:
        raise ConfigError("samples", f"must be >= 1, got {samples}")
    start = time.perf_counter()
    known = problem_inpainting(problem, student.horizon, site=True)
    condition = condition_vector(problem) if student.condition_scaler is not None else None
    batch = student.sample(samples, steps, known=(known.nodes, known.channels, known.values), condition=condition,
                           seed=seed)
    best = rank_samples(None, batch, "defect", gravity=problem.g)[0]
    return batch[best], time.perf_counter() - start
