"""The simple learned baseline: the dataset trajectory whose condition is nearest, as the warm start.

A :class:`TrajectoryLibrary` holds the site-hidden solves of a free-site dataset (the diverts and their
in-flight tails, :mod:`~difftraj_ros.data.free_site`): per solve its condition without the site, the first
18 entries of :func:`~difftraj_ros.diffusion.conditioning.condition_vector` (state and vehicle), and its
trajectory ``(K, 17)``. :meth:`TrajectoryLibrary.nearest` returns the ``k`` trajectories whose conditions
are nearest in the library's standardized units ``(c − mean) / std`` (Euclidean). ``site_selection:
retrieval`` refines them as ``composition`` refines its samples: the nearest dataset divert stands where
the model's prediction would.

File (``.npz``, ``difftraj retrieval-library``): ``conditions (N, 18)`` float64, ``trajectories (N, K, 17)``
float16 (a warm start needs no more: relative rounding 5e-4, which the SCvx refinement removes), ``center (18,)``,
``scale (18,)``.
"""

from pathlib import Path

import numpy as np

from difftraj_ros.core.validation import ConfigError
from difftraj_ros.diffusion.conditioning import SITE, ConditionScaler, condition_vector

BUNDLED_LIBRARY = Path(__file__).resolve().parents[1] / "models" / "retrieval.npz"
STATE_AND_VEHICLE = slice(0, SITE.start)


class TrajectoryLibrary:
    """``conditions (N, 18)``, ``trajectories (N, K, 17)``; distances in units of ``scale`` about ``center``
    (default: the conditions' mean and std, a
    :class:`~difftraj_ros.diffusion.conditioning.ConditionScaler` as a model's)."""

    def __init__(self, conditions, trajectories, center=None, scale=None):
        self.conditions = np.asarray(conditions, dtype=float)
        self.trajectories = np.asarray(trajectories)
        if self.conditions.ndim != 2 or self.trajectories.ndim != 3 or len(self.conditions) != len(self.trajectories) \
                or len(self.conditions) == 0:
            raise ConfigError("library", f"expected (N, 18) conditions and (N, K, 17) trajectories, got "
                                         f"{self.conditions.shape} and {self.trajectories.shape}")
        self.scaler = ConditionScaler.fit(self.conditions) if center is None else ConditionScaler(center, scale)
        self._scaled = self.scaler.transform(self.conditions)

    @classmethod
    def from_solves(cls, problems, trajectories):
        """A library of ``problems`` (``Problem`` s, the site ignored) and their ``trajectories (N, K, 17)``."""
        conditions = np.stack([condition_vector(p)[STATE_AND_VEHICLE] for p in problems])
        return cls(conditions, np.asarray(trajectories, dtype=np.float16))

    @classmethod
    def from_file(cls, path=None):
        path = Path(path) if path is not None else BUNDLED_LIBRARY
        try:
            with np.load(path) as data:
                return cls(data["conditions"], data["trajectories"], data["center"], data["scale"])
        except (OSError, KeyError, ValueError) as exc:
            raise ConfigError(str(path), f"not a trajectory library ({exc})") from exc

    def save(self, path):
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(path, conditions=self.conditions, trajectories=self.trajectories.astype(np.float16),
                            center=self.scaler.center, scale=self.scaler.scale)
        return path

    def nearest(self, problem, k):
        """``(k, K, 17)`` float64: the trajectories of the ``k`` conditions nearest to ``problem``'s, nearest first."""
        query = self.scaler.transform(condition_vector(problem)[STATE_AND_VEHICLE])
        distance = np.linalg.norm(self._scaled - query, axis=1)
        k = min(int(k), len(distance))
        order = np.argpartition(distance, k - 1)[:k]
        return self.trajectories[order[np.argsort(distance[order])]].astype(float)
