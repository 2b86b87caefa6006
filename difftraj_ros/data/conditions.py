"""Problem conditions of the data: training sets and pairs, Table 2 draws, a start state's.

A conditioned model (``diffusion/conditioning.py``) samples ``p(x | c)``, ``c = condition_vector(problem)``
``(20,)``. Training (``difftraj train``) and the distribution / warm-start studies use each problem's
full condition, the landing site included; the composition studies condition as the planner does,
on a start state and vehicle with the site hidden (``studies/composition_evaluation.planner_view``).
"""

import numpy as np

from difftraj_ros.core import layout as L
from difftraj_ros.core.validation import ConfigError
from difftraj_ros.data import dataset as datasets
from difftraj_ros.diffusion.conditioning import condition_vector
from difftraj_ros.vehicle.distribution import ProblemDistribution, problem_rng
from difftraj_ros.vehicle.problem import Problem

# Problem streams: 0 trains, 1 is the held-out set, 2 the warm-start study, 3 the composition studies.
COMPOSITION_SEED = 3


def training_set(path, conditioned=True):
    """``(trajectories (N, K, 17), conditions (N, 20) or None)`` of a dataset folder (or, for an
    unconditioned model only, an ``N × K × 17`` ``.npy`` array)."""
    if not conditioned:
        return datasets.load_training_trajectories(path), None
    if str(path).endswith(".npy"):
        raise ConfigError(str(path), "a conditioned model needs a dataset folder (problem parameters), "
                                     "not a bare trajectory array; or set conditioned: false")
    data = datasets.load(path)
    trajectories = data["trajectories"]
    if len(trajectories) < 2 or not np.all(np.isfinite(trajectories)):
        raise ConfigError(str(path), f"need >= 2 finite converged trajectories, got {len(trajectories)}")
    conditions = np.stack([condition_vector(Problem.from_dict(params)) for params in data["params"]])
    return trajectories, conditions


def free_site_training_set(path):
    """``(trajectories (N, K, 17), conditions (N, 20), site_given (N,) bool)`` of a free-site dataset folder
    (:func:`~difftraj_ros.data.dataset.load_free_site`): a hidden site's condition slot is 0 (and masked)."""
    solves = datasets.load_free_site(path)
    if len(solves) < 2:
        raise ConfigError(str(path), f"need >= 2 converged solves, got {len(solves)}")
    trajectories = np.stack([trajectory for _, trajectory, _ in solves])
    if not np.all(np.isfinite(trajectories)):
        raise ConfigError(str(path), "trajectories contain non-finite values")
    conditions = np.stack([condition_vector(Problem.from_dict(params)) for params, _, _ in solves])
    return trajectories, conditions, np.array([given for _, _, given in solves], dtype=bool)


def table2_conditions(n, seed=COMPOSITION_SEED):
    """Conditions ``(n, 20)`` of the first ``n`` Table 2 draws of stream ``seed``."""
    distribution = ProblemDistribution()
    return np.stack([condition_vector(distribution.sample(problem_rng(seed, i))) for i in range(n)])


def state_condition(state, vehicle=None):
    """Condition ``(20,)`` of a start ``state (14,)`` with ``vehicle`` (Problem fields; default Problem's)."""
    state = np.asarray(state, float)
    problem = Problem(r0=tuple(state[L.R]), v0=tuple(state[L.V]), q0=tuple(state[L.Q]), w0=tuple(state[L.W]),
                      m_wet=float(state[L.M]), **(vehicle or {}))
    return condition_vector(problem)



def training_pairs(dataset):
    """``(conditions (N, 20), trajectories (N, K, 17))`` from a loaded dataset (``dataset.load``)."""
    problems = [Problem.from_dict(params) for params in dataset["params"]]
    return np.stack([condition_vector(p) for p in problems]), dataset["trajectories"]
