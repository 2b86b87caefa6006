"""The paper's Table 2: the distribution of landing problems the dataset is drawn from.

Ranges are uniform; angles in degrees and rates in degrees per unit time at this boundary,
converted once in :meth:`ProblemDistribution.sample`. The initial attitude is
``euler_to_q(yaw = 0, pitch ~ U, roll ~ U)``; the initial z rate is 0.
"""

import dataclasses
from dataclasses import dataclass
from typing import Tuple

import numpy as np

from difftraj_ros.core.quaternion import from_euler_deg
from difftraj_ros.core.validation import as_range
from difftraj_ros.vehicle.problem import Problem

Range = Tuple[float, float]


@dataclass(frozen=True)
class ProblemDistribution:
    """Uniform ranges of Table 2 (``config/dataset.yaml``); ``base`` fields come from Problem."""

    r_x0: Range = (-2.0, 2.0)
    r_y0: Range = (-2.0, 2.0)
    r_z0: Range = (1.0, 4.0)
    v_x0: Range = (-0.5, -0.2)
    v_y0: Range = (-0.5, -0.2)
    v_z0: Range = (-1.0, -0.5)
    pitch0_deg: Range = (-30.0, 30.0)
    roll0_deg: Range = (-30.0, 30.0)
    w_x0_deg_s: Range = (-20.0, 20.0)
    w_y0_deg_s: Range = (-20.0, 20.0)
    landing_x: Range = (-4.0, 4.0)
    landing_y: Range = (-4.0, 4.0)
    m_wet: Range = (2.0, 5.0)
    m_dry: Range = (0.1, 2.0)
    gimbal_max_deg: Range = (10.0, 90.0)
    T_max: Range = (3.0, 10.0)
    T_min: Range = (0.01, 1.0)
    objective: str = "time"

    def __post_init__(self):
        for f in dataclasses.fields(self):
            if f.name != "objective":
                object.__setattr__(self, f.name, as_range(f.name, getattr(self, f.name)))

    def sample(self, rng, **overrides):
        """One :class:`Problem` drawn with ``rng`` (a ``numpy.random.Generator``)."""
        u = lambda bounds: float(rng.uniform(*bounds))  # noqa: E731
        r0 = (u(self.r_x0), u(self.r_y0), u(self.r_z0))
        v0 = (u(self.v_x0), u(self.v_y0), u(self.v_z0))
        pitch, roll = u(self.pitch0_deg), u(self.roll0_deg)
        w0 = tuple(np.radians([u(self.w_x0_deg_s), u(self.w_y0_deg_s), 0.0]))
        site = (u(self.landing_x), u(self.landing_y))
        fields = dict(
            r0=r0, v0=v0, q0=tuple(from_euler_deg(roll, pitch, 0.0)), w0=w0, landing_site=site,
            m_wet=u(self.m_wet), m_dry=u(self.m_dry), gimbal_max_deg=u(self.gimbal_max_deg),
            T_max=u(self.T_max), T_min=u(self.T_min), objective=self.objective,
        )
        fields.update(overrides)
        return Problem(**fields)


def problem_rng(seed, index):
    """The generator of problem ``index`` in the stream ``seed`` (independent of worker order)."""
    return np.random.default_rng([int(seed), int(index)])
